//! The vehicle's MAVLink side as sans-I/O services (DESIGN §1, §5); filled in by the next commits.
