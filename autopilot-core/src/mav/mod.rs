//! The vehicle's MAVLink side as sans-I/O services (docs/design.md §1, §5): bytes in with
//! [`Services::handle`], frames out with [`Services::poll`], the core stepped with
//! [`Services::step`] — all on the vehicle's clock, never the wall clock. The shell
//! (`src/main.rs`) owns sockets, files and time.
//!
//! Identity: MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_QUADROTOR, compid 1, ArduCopter mode numbers.
//! Every frame goes out as MAVLink 2; v1 frames are accepted. See `docs/autopilot-mavlink.md`.

pub mod battery;
mod calibration;
mod commands;
pub mod failsafe;
pub mod frame;
mod ftp;
pub mod geofence;
mod guided;
pub mod link;
pub mod logs;
pub mod magcal;
mod mission;
pub use mission::{ITEM_RETRIES, ITEM_TIMEOUT_US};
mod navstate;
pub mod navtelem;
pub mod params;
pub mod pilot;
pub mod radio;
pub mod setup;
pub mod signing;
pub mod standard_modes;
pub mod streamrates;
pub mod telemetry;
pub mod text;

use crate::{AttitudeTarget, Micros, MotorOutputs, SensorInputs, Vehicle};
use failsafe::{Change, EkfChange, EkfFailsafe, Failsafe};
use frame::{Frame, Payload, Sender, Signer};
use link::{Carrier, Link, LinkConfig, LinkCounters};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{Message, MessageData};
use nalgebra::{UnitQuaternion, Vector3};
use navtelem::GpsView;
use signing::{Signing, SigningCounters, SigningKey};
use telemetry::{Power, Snapshot, TargetEcho};

/// Our component id: the autopilot (MAV_COMP_ID_AUTOPILOT1).
pub const COMPID: u8 = MavComponent::MAV_COMP_ID_AUTOPILOT1 as u8;
/// HEARTBEAT type of a ground station, as the raw byte.
const MAV_TYPE_GCS: u8 = MavType::MAV_TYPE_GCS as u8;
/// HEARTBEAT's `type` byte (after custom_mode u32).
const HEARTBEAT_TYPE_AT: usize = 4;
const HEARTBEAT_US: u64 = 1_000_000;
/// PARAM_VALUEs of a download sent per poll on an unlimited link (keeps bursts small).
const PARAMS_PER_POLL: usize = 32;

/// How the services are set up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Config {
    /// Our system id.
    pub sysid: u8,
    /// The links, by index (the `link` of [`Services::handle`]).
    pub links: Vec<LinkConfig>,
    /// The stored signing key and timestamp, if any.
    pub signing: Option<SigningKey>,
    /// Wall clock at boot in 10 µs units since 2015-01-01 (the signing epoch); 0 if unknown.
    pub signing_epoch_base: u64,
    /// Keep every accepted incoming frame for [`Services::take_received`] (the flight log).
    pub log_received: bool,
}

/// Something the shell has to persist.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// A parameter changed: write the parameter file.
    ParamsChanged,
    /// The signing key or timestamp changed (None: signing switched off).
    SigningChanged(Option<SigningKey>),
    /// A mission list was replaced or cleared: write the mission file.
    MissionChanged,
    /// MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN was accepted (its ACK is queued): motors off, files
    /// written, links closed, then the autopilot starts again (`mav::setup`).
    Reboot,
}

/// One frame to send on one link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    /// Link index.
    pub link: usize,
    /// The whole frame.
    pub bytes: Vec<u8>,
}

/// A NAV_TAKEOFF in progress: climb level to `height` (m, up from the navigation filter's
/// datum), then hover there (flown by the core, `Vehicle::takeoff`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Takeoff {
    height: f64,
}

/// The MAVLink services around the vehicle core.
#[derive(Debug, Clone)]
pub struct Services {
    vehicle: Vehicle,
    sysid: u8,
    links: Vec<Link>,
    signing: Signing,
    signing_persisted_at: u64,
    failsafe: Failsafe,
    ekf_failsafe: EkfFailsafe,
    events: Vec<Event>,
    sensors: SensorInputs,
    battery: battery::Monitor,
    last_step: Option<Micros>,
    now: Micros,
    next_heartbeat: u64,
    target_echo: TargetEcho,
    last_target: Option<Micros>,
    takeoff: Option<Takeoff>,
    /// Home, from the estimate (None until a position).
    home: Option<crate::nav::GeoPoint>,
    /// Set by DO_SET_HOME: arming keeps it.
    home_locked: bool,
    /// Down (NED, m) of the navigation filter where the vehicle last armed.
    takeoff_down: Option<f64>,
    gps: GpsView,
    /// The GPS epoch (ms since the GPS epoch) last seen.
    gps_epoch: Option<u64>,
    unix_at_boot_us: Option<u64>,
    /// The Unix clock came from the GPS: a GCS's SYSTEM_TIME no longer sets it.
    time_from_gps: bool,
    announced: navstate::Announced,
    log_received: bool,
    received: Vec<Vec<u8>>,
    pilot: pilot::Pilot,
    radio_failsafe: failsafe::RadioFailsafe,
    radio: radio::Radio,
    /// Ids of chunked STATUSTEXTs.
    text_ids: text::TextIds,
    /// CURRENT_MODE's state.
    modes: standard_modes::ModeAnnouncer,
    /// The loop's busy share, permille (SYS_STATUS.load).
    load_permille: u16,
    /// The mission, fence and rally lists.
    mission: crate::mission::Store,
    /// A mission upload in progress.
    upload: Option<mission::Upload>,
    /// AUTO's mission executor.
    auto: crate::mission::auto::Auto,
    /// When a refused position target was last announced.
    target_refused_at: Option<Micros>,
    /// The geofence's state and the rally points handed to the vehicle.
    geofence: geofence::State,
    /// The motor test, the ESC calibration, a reboot (`setup.rs`).
    setup: setup::State,
    /// The compass calibration.
    magcal: magcal::MagCal,
    /// The IMU and barometer calibrations (`calibration.rs`).
    calibration: calibration::State,
    /// Every STATUSTEXT said since the flight log last took them (at most
    /// [`LOG_TEXTS_MAX`]: a loop that never takes them keeps only the first).
    log_texts: Vec<String>,
    /// Why the mode last changed (ArduPilot's ModeReason number), for the flight log.
    mode_reason: u8,
    /// The on-board log download (`logs.rs`).
    logs: logs::State,
}

/// STATUSTEXTs kept for the flight log between two steps at most.
pub const LOG_TEXTS_MAX: usize = 64;

/// ArduPilot's ModeReason numbers the services give.
pub mod mode_reason {
    /// ModeReason::UNKNOWN.
    pub const UNKNOWN: u8 = 0;
    /// ModeReason::RC_COMMAND: the mode switch.
    pub const RC_COMMAND: u8 = 1;
    /// ModeReason::GCS_COMMAND.
    pub const GCS_COMMAND: u8 = 2;
}

impl Services {
    /// Services around a vehicle built from `params`.
    pub fn new(params: crate::Params, config: Config) -> Services {
        Services {
            vehicle: Vehicle::new(params),
            sysid: config.sysid,
            links: config.links.into_iter().map(Link::new).collect(),
            signing: Signing::new(config.signing, config.signing_epoch_base),
            signing_persisted_at: 0,
            failsafe: Failsafe::default(),
            ekf_failsafe: EkfFailsafe::default(),
            events: Vec::new(),
            sensors: SensorInputs::default(),
            battery: battery::Monitor::default(),
            last_step: None,
            now: Micros(0),
            next_heartbeat: 0,
            target_echo: TargetEcho::default(),
            last_target: None,
            takeoff: None,
            home: None,
            home_locked: false,
            takeoff_down: None,
            gps: GpsView::default(),
            gps_epoch: None,
            unix_at_boot_us: None,
            time_from_gps: false,
            announced: navstate::Announced::default(),
            log_received: config.log_received,
            received: Vec::new(),
            pilot: pilot::Pilot::default(),
            radio_failsafe: failsafe::RadioFailsafe::default(),
            radio: radio::Radio::default(),
            text_ids: text::TextIds::default(),
            modes: standard_modes::ModeAnnouncer::default(),
            load_permille: 0,
            mission: crate::mission::Store::default(),
            upload: None,
            auto: crate::mission::auto::Auto::default(),
            target_refused_at: None,
            geofence: geofence::State::default(),
            setup: setup::State::default(),
            magcal: magcal::MagCal::default(),
            calibration: calibration::State::default(),
            log_texts: Vec::new(),
            mode_reason: mode_reason::UNKNOWN,
            logs: logs::State::default(),
        }
    }

    /// The samples of the last step as the vehicle used them (calibrations applied).
    pub fn sensors(&self) -> &SensorInputs {
        &self.sensors
    }

    /// The battery monitor's reading (None before the plant reported a battery).
    pub fn battery_reading(&self) -> Option<battery::Reading> {
        self.battery
            .reading(&battery::Settings::of(self.vehicle.params()))
    }

    /// The pilot's channels now (a live override, else the receiver's), µs.
    pub fn rc_pulses(&self) -> [Option<u16>; pilot::CHANNELS] {
        self.rc_view(self.now).pulses
    }

    /// The mission list (item 0 home).
    pub fn mission_items(&self) -> &[crate::mission::Item] {
        self.mission.items(crate::mission::MissionType::Mission)
    }

    /// Home, once set.
    pub fn home(&self) -> Option<crate::nav::GeoPoint> {
        self.home
    }

    /// Why the mode last changed (ArduPilot's ModeReason number; [`mode_reason`]).
    pub fn mode_reason(&self) -> u8 {
        self.mode_reason
    }

    /// The STATUSTEXTs said since the last call, for the flight log.
    pub fn take_log_texts(&mut self) -> Vec<String> {
        std::mem::take(&mut self.log_texts)
    }

    /// The vehicle core.
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    /// Our system id.
    pub fn sysid(&self) -> u8 {
        self.sysid
    }

    /// Counters of one link.
    pub fn link_counters(&self, link: usize) -> LinkCounters {
        let l = &self.links[link];
        LinkCounters {
            framing: l.framing_counters(),
            ..l.counters
        }
    }

    /// Frames refused by the signing policy.
    pub fn signing_counters(&self) -> SigningCounters {
        self.signing.counters
    }

    /// Which failsafes are active.
    pub fn failsafe(&self) -> Failsafe {
        self.failsafe
    }

    /// Pilot input refused since boot (out of range, not from SYSID_MYGCS).
    pub fn pilot_counters(&self) -> pilot::PilotCounters {
        self.pilot.counters
    }

    /// The radio failsafe (FS_THR_ENABLE) is active.
    pub fn radio_failsafe(&self) -> bool {
        self.radio_failsafe.active
    }

    /// What the shell must persist since the last call.
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    /// Accepted incoming frames since the last call (with `log_received`).
    pub fn take_received(&mut self) -> Vec<Vec<u8>> {
        std::mem::take(&mut self.received)
    }

    /// One control step on this step's samples (and battery, if the plant reports one).
    pub fn step(
        &mut self,
        now: Micros,
        sensors: &SensorInputs,
        power: Option<Power>,
    ) -> MotorOutputs {
        self.advance(now);
        if self.last_step.is_none() {
            // The boot banner, as ArduCopter's: firmware and frame.
            for line in text::banner() {
                self.say(MavSeverity::MAV_SEVERITY_INFO, &line);
            }
        }
        self.fly_takeoff(now);
        self.apply_pilot(now);
        self.fly_mission(now);
        self.setup_outputs(now);
        self.magcal_step(now, sensors);
        self.calibration_step(now, sensors);
        let out = self.vehicle.step(now, sensors);
        // Telemetry reports the field as the vehicle uses it (ArduPilot's get_field).
        self.sensors = self.vehicle.corrected(sensors);
        if let Some(p) = power {
            self.battery.sample(now, p);
        }
        self.last_step = Some(now);
        self.track_navigation(now);
        self.geofence_step(now);
        out
    }

    /// Bytes received on `link`: one datagram, or a chunk of a stream.
    pub fn handle(&mut self, now: Micros, link: usize, bytes: &[u8]) {
        self.handle_peer(now, link, 0, bytes);
    }

    /// Bytes from one peer of a link that serves several byte streams (a TCP server's
    /// clients): each peer keeps its own partial frame.
    pub fn handle_peer(&mut self, now: Micros, link: usize, peer: u64, bytes: &[u8]) {
        self.advance(now);
        let Some(l) = self.links.get_mut(link) else {
            return;
        };
        if l.config.carrier == Carrier::Datagram {
            l.framer(peer).push_datagram(bytes);
        } else {
            l.framer(peer).push(bytes);
        }
        while let Some(f) = self.links[link].framer(peer).next_frame() {
            self.on_frame(now, link, f);
        }
    }

    /// A stream peer went away: forget its partial frame.
    pub fn close_peer(&mut self, link: usize, peer: u64) {
        if let Some(l) = self.links.get_mut(link) {
            l.close_peer(peer);
        }
    }

    /// Heartbeats, failsafes, parameter downloads and telemetry due at `now`, as frames per
    /// link. Call it every control step (and while the plant is silent, on extrapolated time).
    pub fn poll(&mut self, now: Micros) -> Vec<Outgoing> {
        self.advance(now);
        self.apply_stream_rates(now);
        self.radio_poll(now);
        self.judge_failsafes(now);
        self.announce_mode(now);
        self.mission_poll(now);
        if now.0 >= self.next_heartbeat {
            self.next_heartbeat = (self.next_heartbeat + HEARTBEAT_US).max(now.0);
            let hb = self.heartbeat();
            self.broadcast(&hb);
        }
        if now.0 >= self.signing_persisted_at + signing::PERSIST_EVERY_US && self.signing.enabled()
        {
            self.signing_persisted_at = now.0;
            self.events
                .push(Event::SigningChanged(self.signing.persistent()));
        }
        let mut out = Vec::new();
        for i in 0..self.links.len() {
            self.links[i].refill(now);
            // A log download takes only what the streams leave.
            if self.send_replies(i, &mut out)
                && self.send_params(i, &mut out)
                && self.send_streams(now, i, &mut out)
            {
                self.send_logs(i, &mut out);
            }
        }
        out
    }

    /// Before the plant's first state the vehicle clock stands at 0, so [`Services::poll`]
    /// sends nothing after its first heartbeat. The shell calls this once per wall second
    /// meanwhile: a heartbeat (MAV_STATE_BOOT) and a STATUSTEXT saying what the vehicle waits
    /// for, so a GCS sees a live vehicle and why it does not fly yet.
    pub fn waiting_for_plant(&mut self, plant: &str) {
        if self.last_step.is_some() {
            return;
        }
        let hb = self.heartbeat();
        self.broadcast(&hb);
        self.say(
            MavSeverity::MAV_SEVERITY_NOTICE,
            &format!("Waiting for the plant on {plant}"),
        );
    }

    fn advance(&mut self, now: Micros) {
        self.now = self.now.max(now);
    }

    fn frame_for(&mut self, link: usize, p: &Payload) -> Vec<u8> {
        let now = self.now.0;
        let seq = self.links[link].seq;
        let ts = self
            .signing
            .enabled()
            .then(|| self.signing.next_timestamp(now));
        let signer = self.signing.key().zip(ts).map(|(key, timestamp)| Signer {
            key,
            link_id: link as u8,
            timestamp,
        });
        frame::encode(
            p,
            Sender {
                sysid: self.sysid,
                compid: COMPID,
                seq,
            },
            signer,
        )
    }

    /// Frame `p`, account it and add it to `out` if the link's budget allows; false if not.
    fn send(&mut self, i: usize, p: &Payload, out: &mut Vec<Outgoing>) -> bool {
        if !self.links[i].fits(frame::framed_len(p, self.signing.enabled())) {
            return false;
        }
        let bytes = self.frame_for(i, p);
        self.links[i].spend(bytes.len());
        out.push(Outgoing { link: i, bytes });
        true
    }

    /// Replies first; false when the budget ran out (the rest waits for the next poll).
    fn send_replies(&mut self, i: usize, out: &mut Vec<Outgoing>) -> bool {
        while let Some(p) = self.links[i].replies.pop_front() {
            if !self.send(i, &p, out) {
                self.links[i].replies.push_front(p);
                return false;
            }
        }
        true
    }

    /// The next PARAM_VALUEs of a download in progress; false when the budget ran out.
    fn send_params(&mut self, i: usize, out: &mut Vec<Outgoing>) -> bool {
        for _ in 0..PARAMS_PER_POLL {
            let Some(index) = self.links[i].param_cursor else {
                return true;
            };
            let Some(msg) = params::value(self.vehicle.params(), index) else {
                self.links[i].param_cursor = None;
                return true;
            };
            if !self.send(i, &(&msg).into(), out) {
                return false;
            }
            self.links[i].param_cursor = Some(index + 1);
        }
        true
    }

    /// Due streams in table order. One that does not fit the budget is not queued: it is
    /// built afresh and tried again next poll; false then (the budget is kept for it).
    fn send_streams(&mut self, now: Micros, i: usize, out: &mut Vec<Outgoing>) -> bool {
        let mut msgs = Vec::new();
        for s in 0..telemetry::STREAMS.len() {
            if !self.links[i].schedule.is_due(now, s) {
                continue;
            }
            msgs.clear();
            self.snapshot(now).build(s, &mut msgs);
            let payloads: Vec<Payload> = msgs.iter().map(Into::into).collect();
            let signed = self.signing.enabled();
            let len = payloads.iter().map(|p| frame::framed_len(p, signed)).sum();
            if !self.links[i].fits(len) {
                return false;
            }
            self.links[i].schedule.sent(now, s);
            for p in &payloads {
                self.send(i, p, out);
            }
        }
        true
    }

    fn snapshot(&self, now: Micros) -> Snapshot<'_> {
        let errors: u64 = self
            .links
            .iter()
            .map(|l| {
                let f = l.framing_counters();
                f.crc_errors + f.unknown_ids + f.bad_flags + l.counters.undecodable
            })
            .sum();
        let s = self.signing.counters;
        Snapshot {
            now,
            status: self.vehicle.status(),
            mode: self.vehicle.mode(),
            armed: self.vehicle.is_armed(),
            sensors: &self.sensors,
            nav: self.vehicle.nav(),
            gps: self.gps,
            battery: self
                .battery
                .reading(&battery::Settings::of(self.vehicle.params())),
            sensors_lost: self.failsafe.sensors_lost || self.last_step.is_none(),
            unix_at_boot_us: self.unix_at_boot_us,
            target: self.target_echo,
            home: self.home,
            home_down: self.home_down(),
            link_errors: errors + s.unsigned + s.bad_signature + s.replay,
            load_permille: self.load_permille,
            mission_current: {
                let m = self.mission_current();
                (m.seq, m.total, m.mission_state, m.mission_mode)
            },
            plan_ids: crate::mission::MissionType::ALL.map(|k| self.mission.plan_id(k)),
            fence: self.fence_report(),
            prearm: self.prearm_bits(),
            magcal: &self.magcal,
            rc: self.rc_view(now),
        }
    }

    fn heartbeat(&self) -> MavMessage {
        let armed = self.vehicle.is_armed();
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let system_status = if self.last_step.is_none() {
            MavState::MAV_STATE_BOOT
        } else if self.failsafe.sensors_lost && armed {
            MavState::MAV_STATE_EMERGENCY
        } else if self.failsafe.any()
            || self.radio_failsafe.active
            || self.battery.level() != battery::Level::None
        {
            MavState::MAV_STATE_CRITICAL
        } else if armed {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.vehicle.mode().number(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: base,
            system_status,
            mavlink_version: MINOR_MAVLINK_VERSION,
        })
    }

    fn broadcast(&mut self, msg: &MavMessage) {
        let p: Payload = msg.into();
        for l in &mut self.links {
            l.queue(p.clone());
        }
    }

    fn reply(&mut self, link: usize, msg: &MavMessage) {
        self.links[link].queue(msg.into());
    }

    /// A text to every link: one STATUSTEXT, or MAVLink 2 chunks when longer than 50 bytes.
    fn say(&mut self, severity: MavSeverity, text: &str) {
        self.keep_for_log(text);
        for t in text::statustexts(severity, text, &mut self.text_ids) {
            self.broadcast(&MavMessage::STATUSTEXT(t));
        }
    }

    fn keep_for_log(&mut self, text: &str) {
        if self.log_texts.len() < LOG_TEXTS_MAX {
            self.log_texts.push(text.to_string());
        }
    }

    /// A text to one link only (answers to that link's requests), chunked as [`Self::say`].
    fn tell(&mut self, link: usize, severity: MavSeverity, text: &str) {
        self.keep_for_log(text);
        for t in text::statustexts(severity, text, &mut self.text_ids) {
            self.reply(link, &MavMessage::STATUSTEXT(t));
        }
    }

    /// The banner to one link (ArduPilot sends it on a parameter download and when asked for
    /// the version, so MAVProxy's `version` shows it).
    fn tell_banner(&mut self, link: usize) {
        for line in text::banner() {
            self.tell(link, MavSeverity::MAV_SEVERITY_INFO, &line);
        }
    }

    fn judge_failsafes(&mut self, now: Micros) {
        let p = self.vehicle.params();
        use crate::params::Id;
        let gcs_action = p.get(Id::FsGcsEnable);
        let inputs = failsafe::Inputs {
            now,
            armed: self.vehicle.is_armed(),
            guided: self.vehicle.mode().is_guided() && self.takeoff.is_none(),
            gcs_enabled: gcs_action != 0.0,
            gcs_timeout: p.get(Id::FsGcsTimeout),
            guid_timeout: p.get(Id::GuidTimeout),
            last_target: self.last_target,
            last_step: self.last_step,
        };
        let mut gcs_text;
        for change in self.failsafe.update(&inputs) {
            let (severity, text) = match change {
                Change::GcsLost => {
                    // FS_GCS_ENABLE 1, 2, 3 and 6 come home (RTL: SmartRTL and DO_LAND_START
                    // are not built); 4 (SmartRTL or LAND), 5 and 7 (brake or LAND) land.
                    let mode = if [4.0, 5.0, 7.0].contains(&gcs_action) {
                        self.land_now()
                    } else {
                        self.rtl_or_land()
                    };
                    gcs_text = format!("Failsafe: GCS lost, {}", mode.name());
                    (MavSeverity::MAV_SEVERITY_CRITICAL, gcs_text.as_str())
                }
                Change::GcsBack => (MavSeverity::MAV_SEVERITY_INFO, "Failsafe cleared: GCS back"),
                Change::TargetLost => (
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Failsafe: attitude target timeout, holding level",
                ),
                Change::TargetBack => (
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Failsafe cleared: attitude target",
                ),
                Change::SensorsLost => (
                    MavSeverity::MAV_SEVERITY_EMERGENCY,
                    "Sensors lost: no data from the plant",
                ),
                Change::SensorsBack => (MavSeverity::MAV_SEVERITY_INFO, "Sensors back"),
            };
            self.say(severity, text);
        }
        self.judge_ekf(now);
        self.judge_radio(now);
        self.judge_battery(now);
    }

    /// A failsafe's return home: RTL where it can be entered (a position and a home), else
    /// LAND, as ArduCopter's `set_mode_RTL_or_land_with_pause`. The mode flown.
    fn rtl_or_land(&mut self) -> crate::Mode {
        self.takeoff = None;
        self.mode_reason = mode_reason::UNKNOWN;
        match self.vehicle.try_set_mode(crate::Mode::Rtl) {
            Ok(()) => crate::Mode::Rtl,
            Err(_) => self.land_now(),
        }
    }

    /// A failsafe's LAND where it is.
    fn land_now(&mut self) -> crate::Mode {
        self.takeoff = None;
        self.mode_reason = mode_reason::UNKNOWN;
        self.vehicle.set_mode(crate::Mode::Land);
        crate::Mode::Land
    }

    /// The battery failsafe (BATT_* parameters), announced once per level.
    fn judge_battery(&mut self, now: Micros) {
        let s = battery::Settings::of(self.vehicle.params());
        let Some(level) = self.battery.judge(now, self.vehicle.is_armed(), &s) else {
            return;
        };
        let action = s.action(level);
        let handled = self.battery.handle(action).then_some(action);
        let (texts, act) = failsafe::battery_event(self.battery.text(level), handled);
        match act {
            Some(battery::Action::Rtl) => {
                self.rtl_or_land();
            }
            Some(battery::Action::Land) => {
                self.land_now();
            }
            Some(battery::Action::None) | None => {}
        }
        for t in texts {
            self.say(MavSeverity::MAV_SEVERITY_WARNING, &t);
        }
    }

    /// The EKF failsafe (FS_EKF_ACTION, FS_EKF_THRESH) and the GPS announcements.
    fn judge_ekf(&mut self, now: Micros) {
        use crate::params::Id;
        let p = self.vehicle.params();
        let nav = self.vehicle.nav();
        let inputs = failsafe::EkfInputs {
            now,
            armed: self.vehicle.is_armed(),
            needs_position: crate::vehicle::needs_position(self.vehicle.mode()),
            action: p.get(Id::FsEkfAction) as u8,
            thresh: p.get(Id::FsEkfThresh),
            ratios: nav.solution().test_ratios,
            flags: nav.solution().flags,
            gps_malformed: nav.counts().gps_malformed,
        };
        for change in self.ekf_failsafe.update(&inputs) {
            if let EkfChange::Triggered { action, .. } = change
                && let Some(m) = action.mode()
            {
                self.takeoff = None;
                self.vehicle.set_mode(m);
            }
            let severity = match change {
                EkfChange::GpsBadData => MavSeverity::MAV_SEVERITY_WARNING,
                _ => MavSeverity::MAV_SEVERITY_CRITICAL,
            };
            for text in change.texts() {
                self.say(severity, &text);
            }
        }
    }

    /// A NAV_TAKEOFF in progress is the core's (`Vehicle::takeoff`): it ends when the core
    /// drops it (a new attitude target, a mode change, disarming).
    fn fly_takeoff(&mut self, _now: Micros) {
        if self
            .takeoff
            .is_some_and(|t| self.vehicle.takeoff_target() != Some(t.height))
        {
            self.takeoff = None;
        }
    }

    fn on_frame(&mut self, now: Micros, link: usize, f: Frame) {
        // SETUP_SIGNING carries the key in clear: never into the flight log.
        if self.log_received && f.msgid != SETUP_SIGNING_DATA::ID {
            self.received.push(f.bytes.clone());
        }
        let Some(authentic) = self.authenticate(now, &f) else {
            return;
        };
        if self.on_raw_frame(now, link, authentic, &f) {
            return;
        }
        let msg = match MavMessage::parse(f.version, f.msgid, &f.payload) {
            Ok(m) => m,
            Err(_) => {
                self.links[link].counters.undecodable += 1;
                return;
            }
        };
        if !self.for_us(msg.target_system_id(), msg.target_component_id()) {
            self.links[link].counters.not_for_us += 1;
            return;
        }
        self.on_message(now, link, (f.sysid, f.compid), authentic, msg);
    }

    /// With a key set, only a frame signed with it may act (mavlink.io message_signing); the
    /// allow-list (RADIO_STATUS, HEARTBEAT) passes unsigned for display only: Some(false).
    /// None: refused (counted and announced).
    fn authenticate(&mut self, now: Micros, f: &Frame) -> Option<bool> {
        match self.signing.check(f) {
            None => Some(true),
            Some(v) if v.authenticated() => Some(true),
            Some(v) if v.accepted() => Some(false),
            Some(v) => {
                self.refused(now, f, v);
                None
            }
        }
    }

    /// The frames read raw, before rust-mavlink parses them, and the unauthenticated ones
    /// that may not act; true when the frame was dealt with here.
    #[allow(deprecated)] // MISSION_ITEM: MAVProxy and older tools still send it.
    fn on_raw_frame(&mut self, now: Micros, link: usize, authentic: bool, f: &Frame) -> bool {
        match f.msgid {
            // HEARTBEAT read raw: its enums are strict in rust-mavlink and a GCS may send
            // values the dialect lacks. Only an authenticated one is a GCS for the failsafe:
            // anyone can send an unsigned one.
            HEARTBEAT_DATA::ID => {
                let p = f.payload_padded(HEARTBEAT_DATA::ENCODED_LEN);
                if authentic && p[HEARTBEAT_TYPE_AT] == MAV_TYPE_GCS {
                    self.failsafe.gcs_heartbeat(now);
                }
                true
            }
            _ if !authentic => true,
            // Commands read raw, so ids the dialect lacks still get their ACK.
            COMMAND_INT_DATA::ID | COMMAND_LONG_DATA::ID => {
                self.on_command_frame(now, link, f);
                true
            }
            // PARAM_SET read raw: a param_type the dialect lacks (255) still gets its answer.
            PARAM_SET_DATA::ID => {
                self.param_set_frame(link, f);
                true
            }
            // COMMAND_ACK read raw: MAVProxy's accelcal confirmation carries a position as the
            // command, which the dialect's MavCmd lacks.
            COMMAND_ACK_DATA::ID => {
                self.calibration_command_ack(now, f);
                true
            }
            // Mission items read raw: a command or frame the dialect lacks gets its refusal.
            MISSION_ITEM_INT_DATA::ID | MISSION_ITEM_DATA::ID => {
                self.mission_item_frame(now, link, f, f.msgid == MISSION_ITEM_INT_DATA::ID);
                true
            }
            _ => false,
        }
    }

    // REQUEST_DATA_STREAM, SET_MODE and MISSION_REQUEST are deprecated in the XML but MAVProxy,
    // QGC's ArduPilot plugin and older scripts still send them.
    #[allow(deprecated)]
    fn on_message(
        &mut self,
        now: Micros,
        link: usize,
        from: (u8, u8),
        authentic: bool,
        msg: MavMessage,
    ) {
        match msg {
            MavMessage::PARAM_REQUEST_LIST(_) => {
                self.tell_banner(link);
                self.links[link].param_cursor = Some(0);
            }
            MavMessage::PARAM_REQUEST_READ(m) => self.param_read(link, &m),
            MavMessage::PARAM_SET(m) => self.param_set(&m),
            MavMessage::MISSION_REQUEST_LIST(m) => self.mission_request_list(link, from, &m),
            MavMessage::MISSION_CLEAR_ALL(m) => self.mission_clear_all(link, from, &m),
            MavMessage::MISSION_COUNT(m) => self.mission_upload(now, link, from, &m),
            MavMessage::MISSION_REQUEST_INT(m) => {
                self.mission_request(link, from, m.seq, m.mission_type, true)
            }
            MavMessage::MISSION_REQUEST(m) => {
                self.mission_request(link, from, m.seq, m.mission_type, false)
            }
            MavMessage::MISSION_SET_CURRENT(m) => self.mission_set_current(link, m.seq),
            MavMessage::MISSION_ACK(m) => self.mission_gcs_ack(link, from, &m),
            MavMessage::FILE_TRANSFER_PROTOCOL(m) => self.ftp(link, from, &m),
            MavMessage::LOG_REQUEST_LIST(_)
            | MavMessage::LOG_REQUEST_DATA(_)
            | MavMessage::LOG_REQUEST_END(_)
            | MavMessage::LOG_ERASE(_) => self.log_message(link, &msg),
            MavMessage::TIMESYNC(m) if m.tc1 == 0 => {
                self.reply(
                    link,
                    &MavMessage::TIMESYNC(TIMESYNC_DATA {
                        tc1: (now.0 * 1000) as i64,
                        ts1: m.ts1,
                        target_system: from.0,
                        target_component: from.1,
                    }),
                );
            }
            MavMessage::SYSTEM_TIME(m) if m.time_unix_usec > 0 && !self.time_from_gps => {
                self.unix_at_boot_us = m.time_unix_usec.checked_sub(now.0);
            }
            MavMessage::SET_ATTITUDE_TARGET(m) => self.attitude_target(now, &m),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => self.position_target_local(now, &m),
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => self.position_target_global(now, &m),
            MavMessage::MANUAL_CONTROL(m) if m.target == 0 || m.target == self.sysid => {
                self.manual_control(now, from.0, &m)
            }
            MavMessage::RC_CHANNELS_OVERRIDE(m) => self.rc_override(now, from.0, &m),
            MavMessage::REQUEST_DATA_STREAM(m) => self.links[link].schedule.request_data_stream(
                now,
                m.req_stream_id as u8,
                m.start_stop,
                m.req_message_rate,
            ),
            MavMessage::SET_MODE(m) => match crate::Mode::try_from(m.custom_mode) {
                Ok(mode) => {
                    self.change_mode(mode);
                }
                Err(_) => self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &text::mode_refused(Some(m.custom_mode), &m.custom_mode.to_string()),
                ),
            },
            MavMessage::SETUP_SIGNING(m) => self.setup_signing(now, link, authentic, &m),
            _ => {}
        }
    }

    fn for_us(&self, system: Option<u8>, component: Option<u8>) -> bool {
        system.is_none_or(|s| s == 0 || s == self.sysid)
            && component.is_none_or(|c| c == 0 || c == COMPID)
    }

    fn set_mode(&mut self, mode: crate::Mode) {
        self.mode_reason = mode_reason::GCS_COMMAND;
        self.modes.intended = Some(mode);
        if mode != self.vehicle.mode() {
            self.takeoff = None;
            self.last_target = None;
        }
        self.vehicle.set_mode(mode);
    }

    /// A frame the signing policy refused: counted there; announced at most once per
    /// [`signing::SAY_REFUSAL_EVERY_US`] so a flood does not become a flood of texts.
    fn refused(&mut self, now: Micros, f: &Frame, verdict: signing::Verdict) {
        if !self.signing.say_refusal(now.0) {
            return;
        }
        let name =
            MavMessage::default_message_from_id(f.msgid).map_or("frame", |m| m.message_name());
        let why = match verdict {
            signing::Verdict::Unsigned => "unsigned",
            signing::Verdict::BadSignature => "bad signature",
            _ => "replayed",
        };
        self.say(
            MavSeverity::MAV_SEVERITY_WARNING,
            &format!("Signing: {why} {name} refused"),
        );
    }

    /// SETUP_SIGNING: with a key set, only signed with it (a `?trusted` link does not let an
    /// unsigned one replace or clear the key; a lost key is recovered by deleting the key file
    /// on the vehicle); with no key, only on a link the operator marked trusted.
    fn setup_signing(&mut self, now: Micros, link: usize, authentic: bool, m: &SETUP_SIGNING_DATA) {
        let allowed = if self.signing.enabled() {
            authentic
        } else {
            self.links[link].config.trusted
        };
        if !allowed {
            if self.signing.say_refusal(now.0) {
                self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    if self.signing.enabled() {
                        "SETUP_SIGNING refused: not signed with the key"
                    } else {
                        "SETUP_SIGNING refused: link is not trusted"
                    },
                );
            }
            return;
        }
        let stored = self.signing.setup(m.secret_key, m.initial_timestamp);
        self.events.push(Event::SigningChanged(stored));
        self.say(
            MavSeverity::MAV_SEVERITY_NOTICE,
            if stored.is_some() {
                "Signing key set"
            } else {
                "Signing disabled"
            },
        );
    }

    fn attitude_target(&mut self, now: Micros, m: &SET_ATTITUDE_TARGET_DATA) {
        if !self.vehicle.mode().is_guided() {
            return;
        }
        use AttitudeTargetTypemask as T;
        let mask = m.type_mask;
        let q = nalgebra::Quaternion::new(
            f64::from(m.q[0]),
            f64::from(m.q[1]),
            f64::from(m.q[2]),
            f64::from(m.q[3]),
        );
        let attitude = if mask.contains(T::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
            self.vehicle.status().attitude
        } else if q.coords.iter().all(|c| c.is_finite()) && q.norm() > 0.5 {
            UnitQuaternion::from_quaternion(q)
        } else {
            return;
        };
        let rate = |ignore: T, v: f32| {
            if mask.contains(ignore) || !v.is_finite() {
                0.0
            } else {
                f64::from(v)
            }
        };
        let roll = T::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE;
        let pitch = T::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE;
        let yaw = T::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE;
        let body_rates = (!mask.contains(roll | pitch | yaw)).then(|| {
            Vector3::new(
                rate(roll, m.body_roll_rate),
                rate(pitch, m.body_pitch_rate),
                rate(yaw, m.body_yaw_rate),
            )
        });
        // Thrust ignored: keep the last target's, or 0.5 (hold height as a climb rate) when
        // this is the first target since the mode was entered.
        let thrust_ignored = mask.contains(T::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE);
        let thrust = if thrust_ignored || !m.thrust.is_finite() {
            if self.last_target.is_some() {
                f64::from(self.target_echo.thrust)
            } else {
                0.5
            }
        } else {
            f64::from(m.thrust)
        };
        // The core limits the target (lean, rates, thrust) and refuses what is not finite.
        if !self.vehicle.set_attitude_target(
            now,
            AttitudeTarget {
                attitude,
                body_rates,
                thrust,
            },
        ) {
            return;
        }
        self.takeoff = None;
        self.last_target = Some(now);
        self.target_echo = TargetEcho {
            type_mask: mask.bits(),
            body_rates: [m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate],
            thrust: thrust as f32,
        };
    }

    /// RC_OVERRIDE_TIME as ArduPilot reads it.
    fn override_timeout(&self) -> pilot::Timeout {
        pilot::Timeout::from_param(self.vehicle.params().get(crate::params::Id::RcOverrideTime))
    }

    /// ArduPilot takes pilot input only from SYSID_MYGCS (GCS_MAVLINK::handle_manual_control,
    /// handle_rc_channels_override); others are counted.
    fn accept_pilot_from(&mut self, sysid: u8) -> bool {
        let mine = f64::from(sysid) == self.vehicle.params().get(crate::params::Id::SysidMygcs);
        if !mine {
            self.pilot.counters.not_my_gcs += 1;
        }
        mine
    }

    fn manual_control(&mut self, now: Micros, sysid: u8, m: &MANUAL_CONTROL_DATA) {
        if self.accept_pilot_from(sysid) {
            self.pilot.manual_control(now, m.x, m.y, m.z, m.r);
            self.apply_pilot(now);
        }
    }

    /// A frame (or the loss) from the board's RC receiver: channels as RC_CHANNELS_OVERRIDE's
    /// would be (a live override still wins on its channel); its loss is FS_THR's radio
    /// failsafe, judged at the next [`Services::poll`].
    pub fn rc_input(&mut self, now: Micros, rc: &pilot::RcInput) {
        self.advance(now);
        self.apply_radio_calibration();
        let p = self.vehicle.params();
        let floor = (p.get(crate::params::Id::FsThrEnable) != 0.0)
            .then(|| p.get(crate::params::Id::FsThrValue) as u16);
        self.pilot.set_throttle_floor(floor);
        self.pilot.receiver(now, rc);
        self.apply_pilot(now);
    }

    fn rc_override(&mut self, now: Micros, sysid: u8, m: &RC_CHANNELS_OVERRIDE_DATA) {
        if !self.accept_pilot_from(sysid) {
            return;
        }
        let raw = [
            m.chan1_raw,
            m.chan2_raw,
            m.chan3_raw,
            m.chan4_raw,
            m.chan5_raw,
            m.chan6_raw,
            m.chan7_raw,
            m.chan8_raw,
            m.chan9_raw,
            m.chan10_raw,
            m.chan11_raw,
            m.chan12_raw,
            m.chan13_raw,
            m.chan14_raw,
            m.chan15_raw,
            m.chan16_raw,
            m.chan17_raw,
            m.chan18_raw,
        ];
        self.pilot.rc_override(now, &raw);
        self.apply_pilot(now);
    }

    /// The sticks to the core at `now`, expired overrides dropped. A throttle without a live
    /// override holds: mid stick (no climb) in ALT_HOLD in flight; zero otherwise, so arming is
    /// not refused for it, a landed vehicle stays down (ArduCopter's ALT_HOLD takes off only
    /// above mid stick) and STABILIZE's radio failsafe takes over in flight.
    fn apply_pilot(&mut self, now: Micros) {
        self.apply_radio_calibration();
        let timeout = self.override_timeout();
        self.pilot.expire(now, timeout);
        let flying = self.vehicle.is_armed() && !self.vehicle.is_landed();
        let hold = if self.vehicle.mode().throttle_is_climb_rate() && flying {
            0.5
        } else {
            0.0
        };
        self.vehicle
            .set_pilot_input(self.pilot.input(now, timeout, hold));
    }

    /// The radio failsafe (FS_THR_ENABLE): the board's RC receiver lost, or STABILIZE without a
    /// live throttle.
    fn judge_radio(&mut self, now: Micros) {
        let timeout = self.override_timeout();
        let inputs = failsafe::RadioInputs {
            enabled: self.vehicle.params().get(crate::params::Id::FsThrEnable) != 0.0,
            armed: self.vehicle.is_armed(),
            manual_throttle: self.vehicle.mode() == crate::Mode::Stabilize,
            landed: self.vehicle.is_landed(),
            seen: self.pilot.seen(),
            throttle: self.pilot.has_throttle(now, timeout),
            receiver_lost: self.pilot.receiver_lost(now),
        };
        let Some(change) = self.radio_failsafe.update(&inputs) else {
            return;
        };
        match change {
            failsafe::RadioChange::Lost(failsafe::RadioAction::Act) => {
                let action = self.vehicle.params().get(crate::params::Id::FsThrEnable);
                if failsafe::radio_comes_home(action) {
                    self.rtl_or_land();
                } else {
                    self.land_now();
                }
            }
            failsafe::RadioChange::Lost(failsafe::RadioAction::Disarm) => self.vehicle.disarm(),
            failsafe::RadioChange::Back => {}
        }
        self.say(MavSeverity::MAV_SEVERITY_WARNING, change.text());
    }

    /// The flight loop's busy share, permille, for SYS_STATUS.load (the loop measures it on the
    /// board's clock; services stepped without a loop report 0).
    pub fn loop_load(&mut self, permille: u16) {
        self.load_permille = permille.min(1000);
    }

    /// A window of loop statistics closed: its figures to every GCS as NAMED_VALUE_FLOATs
    /// (`telemetry::LOOP_VALUES`), since MAVLink has no message for them.
    pub fn loop_window(&mut self, w: &crate::loop_stats::LoopWindow) {
        for m in telemetry::loop_values(self.now, w) {
            self.broadcast(&m);
        }
    }

    /// Tells every GCS that the on-board log stopped (the shell's writer could not go on).
    pub fn log_stopped(&mut self, text: &str) {
        self.say(MavSeverity::MAV_SEVERITY_WARNING, text);
    }

    /// Tells every GCS that the plant sent data that was not used (the shell rate-limits it).
    pub fn bad_plant_data(&mut self, text: &str) {
        self.say(MavSeverity::MAV_SEVERITY_WARNING, text);
    }
}
