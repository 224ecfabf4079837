//! The physical state a GNSS receiver reports, as a plain struct the plant fills in: where the
//! antenna is, how fast it moves, and how good the fix is.

/// Fix quality, the values UBX NAV-PVT `fixType` carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GnssFix {
    /// No fix.
    NoFix,
    /// Dead reckoning only.
    DeadReckoning,
    /// 2D fix.
    Fix2D,
    /// 3D fix.
    Fix3D,
}

impl GnssFix {
    /// The NAV-PVT `fixType` value.
    pub fn wire(self) -> u8 {
        match self {
            GnssFix::NoFix => 0,
            GnssFix::DeadReckoning => 1,
            GnssFix::Fix2D => 2,
            GnssFix::Fix3D => 3,
        }
    }
}

/// What the receiver sees at one epoch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GnssState {
    /// Time since boot, µs (the model turns it into GPS time of week).
    pub time_us: u64,
    /// Latitude, degrees.
    pub latitude_deg: f64,
    /// Longitude, degrees.
    pub longitude_deg: f64,
    /// Altitude above mean sea level, m.
    pub altitude_msl_m: f64,
    /// Geoid separation (ellipsoid height − MSL height), m.
    pub geoid_separation_m: f64,
    /// Velocity north, east, down, m/s.
    pub velocity_ned_mps: [f64; 3],
    /// Fix.
    pub fix: GnssFix,
    /// Satellites used.
    pub satellites: u8,
    /// Horizontal accuracy (1σ), m.
    pub h_acc_m: f64,
    /// Vertical accuracy (1σ), m.
    pub v_acc_m: f64,
    /// Speed accuracy (1σ), m/s.
    pub s_acc_mps: f64,
    /// Position DOP.
    pub pdop: f64,
}

impl GnssState {
    /// A still receiver with a good 3D fix at `latitude_deg`, `longitude_deg`,
    /// `altitude_msl_m` (12 satellites, 1.5 m / 2.5 m / 0.3 m/s accuracy, PDOP 1.4).
    pub fn fixed_at(latitude_deg: f64, longitude_deg: f64, altitude_msl_m: f64) -> GnssState {
        GnssState {
            time_us: 0,
            latitude_deg,
            longitude_deg,
            altitude_msl_m,
            geoid_separation_m: 0.0,
            velocity_ned_mps: [0.0; 3],
            fix: GnssFix::Fix3D,
            satellites: 12,
            h_acc_m: 1.5,
            v_acc_m: 2.5,
            s_acc_mps: 0.3,
            pdop: 1.4,
        }
    }
}
