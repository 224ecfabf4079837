//! ArduCopter's per-link stream-rate parameters `SRn_*` (n = the link's index, 0 to
//! [`SR_LINKS`] − 1, as ArduPilot's SR0… for its serial ports): each names one
//! [`StreamGroup`]'s rate, Hz. A change (PARAM_SET, or the parameter file at start) is applied
//! to that link at the next poll, so a GCS sees the new rate at once; ArduPilot marks them
//! reboot-required, but nothing here needs a reboot to change a rate. REQUEST_DATA_STREAM
//! changes a link's rates without touching the parameters (ArduCopter does not save it
//! either), and SET_MESSAGE_INTERVAL still sets one message. Links past the last SRn keep the
//! default rates.

use super::Services;
use super::telemetry::{GROUPS, GroupRates, StreamGroup};
use crate::Micros;
use crate::params::{Id, Params};

/// Links with `SRn_*` parameters (SR0_* … SR5_*).
pub const SR_LINKS: usize = 6;

/// The parameter-table index of `SRn_<group>` (None past the last link that has them).
pub fn param_index(link: usize, group: StreamGroup) -> Option<usize> {
    (link < SR_LINKS).then(|| Id::Sr0RawSens as usize + link * GROUPS + group as usize)
}

/// The configured rates of a link, Hz (None past the last link that has parameters).
pub fn rates_of(params: &Params, link: usize) -> Option<GroupRates> {
    let mut rates = [0.0; GROUPS];
    for g in StreamGroup::ALL {
        rates[g as usize] = params.by_index(param_index(link, g)?)?.1;
    }
    Some(rates)
}

impl Services {
    /// Apply every link's `SRn_*` parameters that changed since the last poll.
    pub(super) fn apply_stream_rates(&mut self, now: Micros) {
        for i in 0..self.links.len().min(SR_LINKS) {
            if let Some(rates) = rates_of(self.vehicle.params(), i) {
                self.links[i].schedule.configure(now, &rates);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_link_has_every_group_under_ardupilots_name_and_default() {
        let p = Params::default();
        for link in 0..SR_LINKS {
            for g in StreamGroup::ALL {
                let (def, v) = p.by_index(param_index(link, g).unwrap()).unwrap();
                assert_eq!(def.name, format!("SR{link}_{}", g.suffix()));
                assert_eq!(v, g.default_hz(), "{}", def.name);
                assert_eq!(def.unit, "Hz");
            }
        }
        assert_eq!(param_index(SR_LINKS, StreamGroup::RawSens), None);
        assert_eq!(
            rates_of(&p, 0),
            Some(super::super::telemetry::default_rates())
        );
    }
}
