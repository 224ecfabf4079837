//! Kestrel's MAVLink router (not built yet: see README "What is not built yet").
