//! Kestrel's autopilot core (not built yet: see README "What is not built yet").
