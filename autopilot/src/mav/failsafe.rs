//! Failsafes judged on vehicle time: GCS heartbeat lost (FS_GCS_ENABLE, FS_GCS_TIMEOUT), the
//! attitude-target stream gone silent (GUID_TIMEOUT), and the plant gone silent (no sensor
//! samples). Pure state: the services act on the changes and announce them.

use crate::Micros;

/// Sensor samples older than this mean the plant (or the IMU) went silent, s.
pub const SENSOR_TIMEOUT_S: f64 = 0.25;

/// What the failsafes look at, once per poll.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    /// Vehicle time.
    pub now: Micros,
    /// Armed.
    pub armed: bool,
    /// In GUIDED or GUIDED_NOGPS.
    pub guided: bool,
    /// FS_GCS_ENABLE is non-zero.
    pub gcs_enabled: bool,
    /// FS_GCS_TIMEOUT, s.
    pub gcs_timeout: f64,
    /// GUID_TIMEOUT, s.
    pub guid_timeout: f64,
    /// When the last attitude target arrived (None: none since the mode was entered).
    pub last_target: Option<Micros>,
    /// When the last sensor samples were stepped.
    pub last_step: Option<Micros>,
}

/// A failsafe starting or ending.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    /// No GCS heartbeat for FS_GCS_TIMEOUT while armed: LAND.
    GcsLost,
    /// A GCS heartbeat arrived again.
    GcsBack,
    /// No attitude target for GUID_TIMEOUT in GUIDED: the core holds level.
    TargetLost,
    /// Attitude targets arrive again (or the mode or arming changed).
    TargetBack,
    /// No sensor samples for [`SENSOR_TIMEOUT_S`].
    SensorsLost,
    /// Sensor samples arrive again.
    SensorsBack,
}

/// Which failsafes are active.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Failsafe {
    gcs_last: Option<Micros>,
    /// The GCS failsafe is active.
    pub gcs_lost: bool,
    /// The attitude-target failsafe is active.
    pub target_lost: bool,
    /// The plant is silent.
    pub sensors_lost: bool,
}

impl Failsafe {
    /// An authenticated GCS heartbeat arrived at `now`: with signing on, only a signed one
    /// (an unsigned HEARTBEAT is for link display and must never hold this failsafe off).
    pub fn gcs_heartbeat(&mut self, now: Micros) {
        self.gcs_last = Some(now);
    }

    /// Any failsafe active.
    pub fn any(&self) -> bool {
        self.gcs_lost || self.target_lost || self.sensors_lost
    }

    /// Re-judge at `i.now`; returns the changes, in a fixed order.
    pub fn update(&mut self, i: &Inputs) -> Vec<Change> {
        let silent =
            |since: Option<Micros>, limit: f64| since.is_some_and(|t| i.now.secs_since(t) > limit);
        // Once triggered the GCS failsafe stays until a heartbeat returns, even after LAND
        // has disarmed the vehicle; it only triggers while armed, like ArduCopter.
        let gcs =
            i.gcs_enabled && silent(self.gcs_last, i.gcs_timeout) && (i.armed || self.gcs_lost);
        let target = i.armed && i.guided && silent(i.last_target, i.guid_timeout);
        let sensors = silent(i.last_step, SENSOR_TIMEOUT_S);
        let mut changes = Vec::new();
        for (was, now, on, off) in [
            (&mut self.gcs_lost, gcs, Change::GcsLost, Change::GcsBack),
            (
                &mut self.target_lost,
                target,
                Change::TargetLost,
                Change::TargetBack,
            ),
            (
                &mut self.sensors_lost,
                sensors,
                Change::SensorsLost,
                Change::SensorsBack,
            ),
        ] {
            if *was != now {
                *was = now;
                changes.push(if now { on } else { off });
            }
        }
        changes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(t: f64) -> Inputs {
        Inputs {
            now: Micros((t * 1e6) as u64),
            armed: true,
            guided: true,
            gcs_enabled: true,
            gcs_timeout: 5.0,
            guid_timeout: 3.0,
            last_target: Some(Micros(1_000_000)),
            last_step: Some(Micros((t * 1e6) as u64)),
        }
    }

    #[test]
    fn gcs_loss_fires_after_the_timeout_and_clears_on_a_heartbeat() {
        let mut f = Failsafe::default();
        // Not guided: only the GCS failsafe is in play.
        let inputs = |t| Inputs {
            guided: false,
            ..inputs(t)
        };
        f.gcs_heartbeat(Micros(1_000_000));
        assert_eq!(f.update(&inputs(5.9)), vec![]);
        assert_eq!(f.update(&inputs(6.01)), vec![Change::GcsLost]);
        // Disarmed by LAND: still lost until the GCS returns.
        assert_eq!(
            f.update(&Inputs {
                armed: false,
                ..inputs(7.0)
            }),
            vec![]
        );
        f.gcs_heartbeat(Micros(7_000_000));
        assert_eq!(f.update(&inputs(7.1)), vec![Change::GcsBack]);
    }

    #[test]
    fn target_timeout_follows_guid_timeout() {
        let mut f = Failsafe::default();
        assert_eq!(
            f.update(&Inputs {
                gcs_enabled: false,
                ..inputs(3.9)
            }),
            vec![]
        );
        assert_eq!(
            f.update(&Inputs {
                gcs_enabled: false,
                ..inputs(4.1)
            }),
            vec![Change::TargetLost]
        );
        let fresh = Inputs {
            gcs_enabled: false,
            last_target: Some(Micros(4_100_000)),
            ..inputs(4.2)
        };
        assert_eq!(f.update(&fresh), vec![Change::TargetBack]);
    }

    #[test]
    fn a_silent_plant_is_sensor_loss() {
        let mut f = Failsafe::default();
        let stale = Inputs {
            last_step: Some(Micros(0)),
            gcs_enabled: false,
            ..inputs(0.3)
        };
        assert_eq!(f.update(&stale), vec![Change::SensorsLost]);
        assert!(f.any());
    }
}
