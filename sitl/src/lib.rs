//! Kestrel's airframe plant.
