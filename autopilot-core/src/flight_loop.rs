//! The control loop: a [`Board`]'s samples through [`Services`] to its motors, at the board's
//! pace, with the vehicle clock. Sans-I/O like the rest of the core: the board does the waiting
//! and tells the time, the [`Ground`] (the shell's MAVLink links and files) carries the bytes.
//!
//! Per reading: a sample makes vehicle time ([`Clock`]), the links' waiting bytes go in (at
//! most [`INBOUND_PER_STEP`]), the pilot's frame goes in, the core steps, the outputs are
//! clamped and written, and the frames and files due go out. A lost sample steps with no data
//! one period on; silence only serves the links, on the board's wall clock.
//!
//! Each step is timed on the board's monotonic clock, from its reading coming back to its
//! frames going out ([`LoopStats`]): the busy share is SYS_STATUS.load, and every
//! [`loop_stats::WINDOW_US`] of vehicle time the window's figures go to the GCS and, with the
//! next delivery, to the shell's log.
//!
//! Why the links are a second trait and not closures: receive, deliver and "stop?" share the
//! shell's state (channels, counters, the writer's queue), and a scripted test ground is then
//! one struct.

use crate::board::{Board, Reading};
use crate::flight_log::{FlightLog, LogOutput};
use crate::loop_stats::{self, LoopStats, LoopWindow};
use crate::mav::signing::SigningKey;
use crate::mav::{Event, Outgoing, Services};
use crate::params::Id;
use crate::{Micros, MotorOutputs, SensorInputs};

/// Inbound items handled per step at most, so a flood cannot stall the loop.
pub const INBOUND_PER_STEP: usize = 256;

/// Least vehicle time between two STATUSTEXTs of the board's complaints, µs.
pub const COMPLAIN_EVERY_US: u64 = 5_000_000;

/// Least board time between two "waiting" notices while no sample has arrived, µs.
pub const WAITING_EVERY_US: u64 = 1_000_000;

/// Something that arrived from a link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Inbound {
    /// A datagram, or a chunk of one peer's stream.
    Bytes {
        /// Link index.
        link: usize,
        /// The peer on a link that serves several streams (0 otherwise).
        peer: u64,
        /// The bytes.
        bytes: Vec<u8>,
    },
    /// A stream peer went away.
    Closed {
        /// Link index.
        link: usize,
        /// The peer.
        peer: u64,
    },
}

/// What a step gave the shell to carry out.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Delivery {
    /// Vehicle time of the step.
    pub now: Micros,
    /// Frames to send, per link.
    pub frames: Vec<Outgoing>,
    /// Frames accepted since the last step (services built with `log_received`), for a
    /// flight log.
    pub received: Vec<Vec<u8>>,
    /// The parameter file's new text, if a parameter changed.
    pub params: Option<String>,
    /// The signing state to store, if it changed (`Some(None)`: signing switched off).
    pub signing: Option<Option<SigningKey>>,
    /// The mission store file's new text, if a list changed.
    pub mission: Option<String>,
    /// The loop's figures of the window that closed at the previous step, for the flight log
    /// (ArduPilot's PM message).
    pub loop_window: Option<LoopWindow>,
    /// The on-board flight log's records of this step, and whether a file starts or stops.
    pub log: LogOutput,
    /// A reboot was accepted (its ACK is in `frames`): the loop ends after this delivery, with
    /// the motors off, and the shell starts the autopilot again.
    pub reboot: bool,
}

/// The shell's side of the loop: the MAVLink links and the files.
pub trait Ground {
    /// The next item from a link, without waiting (`None`: nothing waiting).
    fn receive(&mut self) -> Option<Inbound>;
    /// A step's frames and files; must not block the loop (a full link drops and counts).
    fn deliver(&mut self, d: Delivery);
    /// The shell asked the loop to end (SIGINT, SIGTERM).
    fn stop_requested(&self) -> bool;
}

/// The vehicle's clock: the board's sample time plus an offset that only grows, so vehicle
/// time stays monotonic across silences and plant restarts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Clock {
    offset_us: i64,
    /// (vehicle time, board's monotonic time) at the last reading.
    last: Option<(Micros, Micros)>,
    period_us: u64,
}

impl Clock {
    /// A clock for a loop of `period_us`.
    pub fn new(period_us: u64) -> Clock {
        Clock {
            offset_us: 0,
            last: None,
            period_us: period_us.max(1),
        }
    }

    /// Vehicle time of a sample taken at the board's `time`, read at `mono`.
    pub fn on_sample(&mut self, time: Micros, mono: Micros) -> Micros {
        let hw = time.0 as i64;
        let mut t = hw + self.offset_us;
        if let Some((last, _)) = self.last
            && t <= last.0 as i64
        {
            // The plant restarted, or vehicle time ran past it while it was silent.
            self.offset_us = last.0 as i64 + self.period_us as i64 - hw;
            t = hw + self.offset_us;
        }
        let now = Micros(t.max(0) as u64);
        self.last = Some((now, mono));
        now
    }

    /// A sample that came but was not usable still was a period: one period on.
    pub fn lost(&mut self, mono: Micros) -> Micros {
        let now = match self.last {
            Some((t, _)) => Micros(t.0 + self.period_us),
            None => Micros(0),
        };
        self.last = Some((now, mono));
        now
    }

    /// While the board is silent vehicle time runs on its wall clock (0 before any sample).
    pub fn extrapolated(&mut self, mono: Micros) -> Micros {
        match self.last {
            Some((t, at)) => {
                let now = Micros(t.0 + mono.0.saturating_sub(at.0));
                self.last = Some((now, mono));
                now
            }
            None => Micros(0),
        }
    }
}

/// The flight loop around the services.
pub struct FlightLoop {
    services: Services,
    clock: Clock,
    waiting_said: Option<Micros>,
    complained: Option<Micros>,
    stats: LoopStats,
    /// A window closed, to go out with the next delivery.
    window: Option<LoopWindow>,
    /// The on-board log's recorder, stepped after every control step.
    log: FlightLog,
    /// What the last step wrote to the motors (RCOU).
    written: MotorOutputs,
}

/// Switches the board's motors off if a panic unwinds through the loop.
struct OffOnPanic<'a, B: Board>(&'a mut B);

impl<B: Board> Drop for OffOnPanic<'_, B> {
    fn drop(&mut self) {
        if std::thread::panicking()
            && let Err(e) = self.0.motors_off()
        {
            tracing::error!("motors off after a panic: {e}");
        }
    }
}

impl FlightLoop {
    /// The loop around `services` at `rate_hz` (the board's sample rate).
    pub fn new(services: Services, rate_hz: u16) -> FlightLoop {
        let period_us = 1_000_000 / u64::from(rate_hz.max(1));
        let log = FlightLog::new(services.vehicle().params());
        FlightLoop {
            log,
            written: MotorOutputs { pwm_us: [0.0; 4] },
            services,
            clock: Clock::new(period_us),
            waiting_said: None,
            complained: None,
            stats: LoopStats::new(period_us, loop_stats::WINDOW_US),
            window: None,
        }
    }

    /// The loop's timing statistics (the last window, the running load).
    pub fn loop_stats(&self) -> &LoopStats {
        &self.stats
    }

    /// The services (the vehicle, counters).
    pub fn services(&self) -> &Services {
        &self.services
    }

    /// Runs until the ground asks to stop (`Ok`) or the board fails (its error); either way
    /// the board's motors are off when it returns, and the frames and files due are delivered.
    pub fn run<B: Board, G: Ground>(
        &mut self,
        board: &mut B,
        ground: &mut G,
    ) -> Result<(), B::Error> {
        let guard = OffOnPanic(board);
        let board = &mut *guard.0;
        let ended = self.fly(board, ground);
        let now = self.clock.extrapolated(board.monotonic());
        self.flush(now, ground, false);
        let off = board.motors_off();
        match ended {
            Err(e) => {
                if let Err(off) = off {
                    tracing::error!("motors off after a board error: {off}");
                }
                Err(e)
            }
            Ok(()) => off,
        }
    }

    fn fly<B: Board, G: Ground>(&mut self, board: &mut B, ground: &mut G) -> Result<(), B::Error> {
        // A reboot ends the loop like a stop: the motors off, the last frames and files out.
        while !ground.stop_requested() && !self.services.rebooting() {
            let reading = board.read()?;
            let mono = board.monotonic();
            let stepped = !matches!(reading, Reading::Silent);
            let now = match reading {
                Reading::Sample(s) => {
                    let now = self.clock.on_sample(s.time, mono);
                    self.drain(now, ground);
                    if let Some(rc) = &s.pilot {
                        self.services.rc_input(now, rc);
                    }
                    let out = self.services.step(now, &s.sensors, s.power);
                    self.written = self.safe(out);
                    board.write_motors(&self.written)?;
                    now
                }
                Reading::Lost => {
                    let now = self.clock.lost(mono);
                    self.drain(now, ground);
                    let out = self.services.step(now, &SensorInputs::default(), None);
                    self.written = self.safe(out);
                    board.write_motors(&self.written)?;
                    now
                }
                Reading::Silent => {
                    let now = self.clock.extrapolated(mono);
                    self.drain(now, ground);
                    if self
                        .waiting_said
                        .is_none_or(|t| mono.0.saturating_sub(t.0) >= WAITING_EVERY_US)
                    {
                        self.waiting_said = Some(mono);
                        self.services.waiting_for_plant(&board.source());
                    }
                    now
                }
            };
            if let Some(text) = board.take_complaint()
                && self
                    .complained
                    .is_none_or(|t| now.0.saturating_sub(t.0) >= COMPLAIN_EVERY_US)
            {
                self.complained = Some(now);
                self.services.bad_plant_data(&text);
            }
            self.flush(now, ground, stepped);
            if stepped {
                let end = board.monotonic();
                if let Some(w) = self.stats.record(now, mono, end) {
                    self.services.loop_window(&w);
                    self.window = Some(w);
                }
                self.services.loop_load(self.stats.load_permille());
            }
        }
        Ok(())
    }

    /// The outputs within MOT_PWM_MIN..=MOT_PWM_MAX, and MOT_PWM_MIN on every motor while
    /// disarmed (or for a value that is not a number): the core keeps them so already, and
    /// the edge holds it whatever a future change to the core does. The one exception, named
    /// here: a setup procedure's outputs while disarmed (the motor test, ESC calibration:
    /// `Vehicle::test_outputs`), within the same range.
    fn safe(&self, out: MotorOutputs) -> MotorOutputs {
        let vehicle = self.services.vehicle();
        let p = vehicle.params();
        let (min, max) = (p.get(Id::MotPwmMin), p.get(Id::MotPwmMax));
        let armed = vehicle.is_armed();
        let (out, live) = match vehicle.test_outputs() {
            Some(t) if !armed => (MotorOutputs { pwm_us: t.pwm_us }, true),
            _ => (out, armed),
        };
        MotorOutputs {
            pwm_us: out.pwm_us.map(|v| {
                if live && !v.is_nan() {
                    v.clamp(min, max)
                } else {
                    min
                }
            }),
        }
    }

    fn drain<G: Ground>(&mut self, now: Micros, ground: &mut G) {
        for _ in 0..INBOUND_PER_STEP {
            match ground.receive() {
                Some(Inbound::Bytes { link, peer, bytes }) => {
                    self.services.handle_peer(now, link, peer, &bytes)
                }
                Some(Inbound::Closed { link, peer }) => self.services.close_peer(link, peer),
                None => break,
            }
        }
    }

    fn flush<G: Ground>(&mut self, now: Micros, ground: &mut G, stepped: bool) {
        let received = self.services.take_received();
        let frames = self.services.poll(now);
        let window = self.window.take();
        // Records only of control steps: vehicle time of a silence is the board's guess.
        let log = if stepped {
            self.log
                .step(now, &mut self.services, &self.written, window.as_ref())
        } else {
            LogOutput::default()
        };
        let (mut params_changed, mut signing, mut mission) = (false, None, false);
        let mut reboot = false;
        for e in self.services.take_events() {
            match e {
                Event::ParamsChanged => params_changed = true,
                Event::SigningChanged(s) => signing = Some(s),
                Event::MissionChanged => mission = true,
                Event::Reboot => reboot = true,
            }
        }
        // One file text per step however many PARAM_SETs it took.
        let params = params_changed.then(|| self.services.params_file());
        ground.deliver(Delivery {
            now,
            frames,
            received,
            params,
            signing,
            mission: mission.then(|| self.services.mission_file()),
            loop_window: window,
            log,
            reboot,
        });
    }
}
