//! Per-link stream rates as ArduCopter's SRn_* parameters, on simulated time without sockets:
//! a scripted GCS talks to `Services` and counts what each link gets.

// REQUEST_DATA_STREAM is deprecated in the XML, but MAVProxy and QGC's ArduPilot plugin send it.
#![allow(deprecated)]

use autopilot_core::mav::frame::{self, Framer};
use autopilot_core::mav::{Config, Event, Services};
use autopilot_core::{Micros, Params, SensorInputs};
use mavlink::dialects::ardupilotmega::*;

mod common;
use common::*;

/// ATTITUDE, the EXTRA1 stream.
const ATTITUDE: u32 = 30;
/// GLOBAL_POSITION_INT, a POSITION stream.
const GPI: u32 = 33;

/// The bench's vehicle at rest, without the truth these tests never fly on.
fn at_rest() -> SensorInputs {
    SensorInputs {
        truth: None,
        ..common::at_rest()
    }
}

struct Bench {
    s: Services,
    now: u64,
    framers: Vec<Framer>,
    /// (link, message id, message)
    seen: Vec<(usize, u32, MavMessage)>,
}

impl Bench {
    fn new(links: usize, params: Params) -> Bench {
        let config = Config {
            sysid: 1,
            links: (0..links).map(|i| datagram(format!("link{i}"))).collect(),
            signing: None,
            signing_epoch_base: 0,
            log_received: false,
        };
        Bench {
            s: Services::new(params, config),
            now: 0,
            framers: vec![Framer::default(); links],
            seen: Vec::new(),
        }
    }

    fn send(&mut self, link: usize, msg: &MavMessage) {
        let bytes = frame::encode(&msg.into(), GCS, None);
        self.s.handle(Micros(self.now), link, &bytes);
    }

    fn run(&mut self, secs: f64) {
        let end = self.now + (secs * 1e6) as u64;
        while self.now < end {
            self.now += STEP_US;
            self.s.step(Micros(self.now), &at_rest(), None);
            for o in self.s.poll(Micros(self.now)) {
                self.framers[o.link].push(&o.bytes);
                while let Some(f) = self.framers[o.link].next_frame() {
                    let m = mavlink::Message::parse(f.version, f.msgid, &f.payload)
                        .expect("our frames parse");
                    self.seen.push((o.link, f.msgid, m));
                }
            }
        }
    }

    /// Messages `msgid` per second on each link over the next `secs` s.
    fn rates(&mut self, msgid: u32, secs: f64) -> Vec<f64> {
        self.seen.clear();
        self.run(secs);
        (0..self.framers.len())
            .map(|l| {
                let n = self
                    .seen
                    .iter()
                    .filter(|(link, id, _)| *link == l && *id == msgid)
                    .count();
                n as f64 / secs
            })
            .collect()
    }

    fn param_set(&mut self, link: usize, name: &str, value: f32) {
        self.send(
            link,
            &MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
        );
    }

    fn request_data_stream(&mut self, link: usize, id: MavDataStream, hz: u16, start_stop: u8) {
        self.send(
            link,
            &MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
                req_message_rate: hz,
                target_system: 1,
                target_component: 1,
                req_stream_id: id,
                start_stop,
            }),
        );
    }

    fn param(&self, name: &str) -> f64 {
        self.s.vehicle().params().get_by_name(name).unwrap()
    }
}

fn near(got: f64, want: f64) -> bool {
    (got - want).abs() <= 0.1 * want.max(1.0)
}

#[test]
fn a_param_set_of_one_links_rate_changes_that_link_at_once() {
    let mut b = Bench::new(2, Params::default());
    b.run(0.5);
    let r = b.rates(ATTITUDE, 2.0);
    assert!(near(r[0], 10.0) && near(r[1], 10.0), "defaults: {r:?}");
    b.param_set(0, "SR1_EXTRA1", 25.0);
    // The PARAM_VALUE echo and the file write, as for every parameter.
    b.run(0.01);
    assert!(b.seen.iter().any(|(_, _, m)| matches!(m,
        MavMessage::PARAM_VALUE(p) if p.param_id.to_str().unwrap() == "SR1_EXTRA1" && p.param_value == 25.0)));
    assert_eq!(b.s.take_events(), vec![Event::ParamsChanged]);
    let r = b.rates(ATTITUDE, 2.0);
    assert!(near(r[1], 25.0), "link 1 at its new SR1_EXTRA1: {r:?}");
    assert!(near(r[0], 10.0), "link 0 keeps SR0_EXTRA1: {r:?}");
    // 0 stops the group on that link.
    b.param_set(0, "SR1_EXTRA1", 0.0);
    b.run(0.01);
    assert_eq!(b.rates(ATTITUDE, 2.0)[1], 0.0);
    // Out of ArduPilot's 0..50 Hz: refused, the rate stays.
    b.param_set(0, "SR0_EXTRA1", 400.0);
    b.run(0.01);
    assert_eq!(b.param("SR0_EXTRA1"), 10.0);
}

#[test]
fn request_data_stream_sets_the_link_not_the_parameter() {
    let mut b = Bench::new(2, Params::default());
    b.run(0.5);
    b.s.take_events();
    b.request_data_stream(0, MavDataStream::MAV_DATA_STREAM_EXTRA1, 5, 1);
    let r = b.rates(ATTITUDE, 2.0);
    assert!(near(r[0], 5.0) && near(r[1], 10.0), "{r:?}");
    // ArduCopter keeps it in RAM only: no parameter change, nothing written.
    assert_eq!(b.param("SR0_EXTRA1"), 10.0);
    assert!(b.s.take_events().is_empty());
    // start_stop other than 0 and 1 is ignored, as in ArduPilot; 0 stops.
    b.request_data_stream(0, MavDataStream::MAV_DATA_STREAM_EXTRA1, 40, 2);
    assert!(near(b.rates(ATTITUDE, 2.0)[0], 5.0));
    b.request_data_stream(0, MavDataStream::MAV_DATA_STREAM_EXTRA1, 40, 0);
    assert_eq!(b.rates(ATTITUDE, 2.0)[0], 0.0);
    // A later change of the parameter applies again.
    b.param_set(0, "SR0_EXTRA1", 20.0);
    b.run(0.01);
    assert!(near(b.rates(ATTITUDE, 2.0)[0], 20.0));
}

#[test]
fn all_streams_spares_params_and_ungrouped_streams() {
    let mut b = Bench::new(1, Params::default());
    b.run(0.5);
    b.request_data_stream(0, MavDataStream::MAV_DATA_STREAM_ALL, 8, 1);
    assert!(near(b.rates(GPI, 2.0)[0], 8.0));
    assert!(near(b.rates(ATTITUDE, 2.0)[0], 8.0));
    // PID_TUNING is in no group here (ArduPilot sends it only for GCS_PID_MASK axes).
    assert_eq!(b.rates(194, 1.0)[0], 0.0);
}

#[test]
fn set_message_interval_still_sets_one_message_and_0_means_the_links_rate() {
    let mut b = Bench::new(1, Params::default());
    b.run(0.5);
    let interval = |b: &mut Bench, us: f32| {
        b.send(
            0,
            &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: GPI as f32,
                param2: us,
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            }),
        )
    };
    interval(&mut b, 50_000.0);
    let gpi = b.rates(GPI, 2.0)[0];
    let lpn = b.rates(32, 2.0)[0];
    assert!(near(gpi, 20.0) && near(lpn, 4.0), "{gpi} {lpn}");
    // The default (0) is the link's POSITION rate now, from its SR0_POSITION.
    b.param_set(0, "SR0_POSITION", 6.0);
    b.run(0.01);
    interval(&mut b, 50_000.0);
    interval(&mut b, 0.0);
    assert!(near(b.rates(GPI, 2.0)[0], 6.0));
}

#[test]
fn the_parameter_file_sets_each_links_rates_at_start_and_links_past_sr5_keep_the_defaults() {
    let mut p = Params::default();
    p.set("SR2_POSITION", 8.0).unwrap();
    p.set("SR5_POSITION", 1.0).unwrap();
    let mut b = Bench::new(7, p);
    b.run(0.5);
    let r = b.rates(GPI, 3.0);
    assert!(near(r[2], 8.0), "{r:?}");
    assert!(near(r[5], 1.0), "{r:?}");
    for l in [0, 1, 3, 4, 6] {
        assert!(near(r[l], 4.0), "link {l}: {r:?}");
    }
}
