//! gcs-bridge: a MAVLink router for companion computers and telemetry radios.
//!
//! The core (framing, routing, filters, QoS queue, signing checks, tlog records, counters) is
//! plain structs stepped with explicit time and input; `endpoint` and the binary are the shell
//! that owns sockets, devices, tasks and the wall clock.

#![warn(missing_docs)]

pub mod config;
pub mod endpoint;
pub mod filter;
pub mod framing;
pub mod hub;
pub mod qos;
pub mod routing;
pub mod signing;
pub mod stats;
pub mod supervisor;
pub mod tlog;
