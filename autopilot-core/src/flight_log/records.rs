//! One function per message: what the vehicle did, as that message's fields.

use super::formats as fm;
use super::{Settings, bits, put};
use crate::loop_stats::LoopWindow;
use crate::mav::Services;
use crate::params::Id;
use crate::{GpsSample, Micros, Mode, MotorOutputs};
use kestrel_dataflash::Field::{self, F, I, S, U};
use nalgebra::UnitQuaternion;

/// A step's recording context.
pub(super) struct Recorder<'a> {
    pub buf: &'a mut Vec<u8>,
    pub now: Micros,
    pub services: &'a Services,
    pub settings: Settings,
}

/// Roll, pitch, yaw of `q`, degrees, yaw 0..360 (ArduPilot's ATT.Yaw).
fn degrees(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let (r, p, y) = q.euler_angles();
    [
        r.to_degrees(),
        p.to_degrees(),
        y.to_degrees().rem_euclid(360.0),
    ]
}

/// NaN where Kestrel has no value for one of ArduPilot's float fields.
const NONE: Field<'static> = F(f64::NAN);

impl Recorder<'_> {
    fn t(&self) -> Field<'static> {
        U(self.now.0)
    }

    fn put(&mut self, f: &kestrel_dataflash::Format, fields: &[Field]) {
        put(self.buf, f, fields);
    }

    pub fn param(&mut self, name: &str, value: f64, default: f64) {
        let t = self.t();
        self.put(&fm::PARM, &[t, S(name), F(value), F(default)]);
    }

    pub fn all_params(&mut self) {
        let p = self.services.vehicle().params();
        for i in 0..p.len() {
            if let Some((def, v)) = p.by_index(i) {
                put(
                    self.buf,
                    &fm::PARM,
                    &[U(self.now.0), S(def.name), F(v), F(def.default)],
                );
            }
        }
    }

    pub fn event(&mut self, id: u8) {
        let t = self.t();
        self.put(&fm::EV, &[t, U(id.into())]);
    }

    pub fn error(&mut self, subsystem: u8, code: u8) {
        let t = self.t();
        self.put(&fm::ERR, &[t, U(subsystem.into()), U(code.into())]);
    }

    pub fn mode(&mut self, mode: Mode, reason: u8) {
        let (t, n) = (self.t(), U(mode.number().into()));
        self.put(&fm::MODE, &[t, n, n, U(reason.into())]);
    }

    pub fn message(&mut self, text: &str) {
        let t = self.t();
        self.put(&fm::MSG, &[t, S(text)]);
    }

    /// CMD of every mission item (ArduPilot's Write_EntireMission).
    pub fn mission(&mut self) {
        let items = self.services.mission_items();
        let total = items.len() as u64;
        for (seq, it) in items.iter().enumerate() {
            let [p1, p2, p3, p4] = it.params.map(f64::from);
            put(
                self.buf,
                &fm::CMD,
                &[
                    U(self.now.0),
                    U(total),
                    U(seq as u64),
                    U(it.command.into()),
                    F(p1),
                    F(p2),
                    F(p3),
                    F(p4),
                    I(it.x.into()),
                    I(it.y.into()),
                    F(it.z.into()),
                    U(it.frame.into()),
                ],
            );
        }
    }

    /// ATT, RATE and Kestrel's FFK.
    pub fn attitude(&mut self, outputs: &MotorOutputs) {
        let _ = outputs;
        let v = self.services.vehicle();
        let st = v.status();
        let des = degrees(&st.attitude_target);
        let est = degrees(&st.estimate);
        let aekf = if v.params().get(Id::EstTruth) != 0.0 {
            10
        } else {
            0
        };
        let t = self.t();
        let att = [
            t,
            F(des[0]),
            F(est[0]),
            F(des[1]),
            F(est[1]),
            F(des[2]),
            F(est[2]),
            U(aekf),
        ];
        put(self.buf, &fm::ATT, &att);
        let p = v.params();
        let gyro = self.services.sensors().gyro.unwrap_or_default();
        let tmax = [Id::AtcRllTmax, Id::AtcPitTmax, Id::AtcYawTmax].map(|id| p.get(id));
        let out = |k: usize| F(st.torque[k] / tmax[k]);
        let up_accel = self.services.sensors().accel.map_or(f64::NAN, |a| {
            -((st.estimate * a).z + p.get(Id::VehGravity)) * 100.0
        });
        let rate = [
            t,
            NONE,
            F(gyro.x.to_degrees()),
            out(0),
            NONE,
            F(gyro.y.to_degrees()),
            out(1),
            NONE,
            F(gyro.z.to_degrees()),
            out(2),
            NONE,
            F(up_accel),
            F(st.thrust / v.max_thrust()),
        ];
        put(self.buf, &fm::RATE, &rate);
        let r = st.reference.map(f64::to_degrees);
        let ff = [
            t,
            F(r[0]),
            F(r[1]),
            F(r[2]),
            F(st.pid[0].ff),
            F(st.pid[1].ff),
            F(st.pid[2].ff),
        ];
        put(self.buf, &fm::FFK, &ff);
    }

    /// PIDR, PIDP, PIDY: reference and measured angle (rad), the modified PID's terms.
    pub fn pids(&mut self) {
        let st = self.services.vehicle().status();
        let (r, p, y) = st.attitude.euler_angles();
        let actual = [r, p, y];
        for (k, f) in [fm::PIDR, fm::PIDP, fm::PIDY].iter().enumerate() {
            let terms = st.pid[k];
            self.pid(f, st.reference[k], actual[k], &terms, st.saturated);
        }
    }

    fn pid(
        &mut self,
        f: &kestrel_dataflash::Format,
        target: f64,
        actual: f64,
        t: &crate::PidTerms,
        limit: bool,
    ) {
        let now = self.t();
        let fields = [
            now,
            F(target),
            F(actual),
            F(t.error),
            F(t.p),
            F(t.i),
            F(t.d),
            F(t.ff),
            F(1.0),
            F(0.0),
            U(limit.into()),
            F(t.d2),
        ];
        self.put(f, &fields);
    }

    pub fn imu(&mut self) {
        let s = self.services.sensors();
        let (g, a) = (s.gyro, s.accel);
        let (gv, av) = (g.unwrap_or_default(), a.unwrap_or_default());
        let hz = self.services.vehicle().params().get(Id::SchedLoopRate);
        let fields = [
            self.t(),
            U(0),
            F(gv.x),
            F(gv.y),
            F(gv.z),
            F(av.x),
            F(av.y),
            F(av.z),
            U(0),
            U(0),
            NONE,
            U(g.is_some().into()),
            U(a.is_some().into()),
            F(hz),
            F(hz),
        ];
        put(self.buf, &fm::IMU, &fields);
    }

    /// XKFK and POS: the navigation filter's solution.
    pub fn position(&mut self) {
        let nav = self.services.vehicle().nav();
        let sol = nav.solution();
        let e = degrees(&sol.attitude);
        let (p, vel) = (sol.position_ned, sol.velocity_ned);
        let t = self.t();
        let fields = [
            t,
            F(e[0]),
            F(e[1]),
            F(e[2]),
            F(vel.x),
            F(vel.y),
            F(vel.z),
            F(p.x),
            F(p.y),
            F(p.z),
            U(sol.flags.bits().into()),
        ];
        put(self.buf, &fm::XKFK, &fields);
        let Some(origin) = nav.origin() else {
            return;
        };
        let here = origin.offset(&p);
        let rel_home = self
            .services
            .home()
            .map_or(f64::NAN, |h| here.altitude_m - h.altitude_m);
        let pos = [
            t,
            F(here.latitude_deg),
            F(here.longitude_deg),
            F(here.altitude_m),
            F(rel_home),
            F(-p.z),
        ];
        put(self.buf, &fm::POS, &pos);
    }

    /// The 10 Hz records: CTUN and PIDA, RCIN, BARO, MAG, BAT, as the bitmask says.
    pub fn medium(&mut self, s: &Settings) {
        if s.on(bits::CTUN) {
            self.ctun();
        }
        if s.on(bits::RCIN) {
            let pulses = self.services.rc_pulses();
            self.channels(&fm::RCIN, |ch| {
                pulses.get(ch).copied().flatten().unwrap_or(0)
            });
        }
        if s.on(bits::IMU) {
            self.baro();
        }
        if s.on(bits::COMPASS) {
            self.mag();
        }
        if s.on(bits::CURRENT) {
            self.bat();
        }
    }

    /// RCOU: the outputs written to the motors.
    pub fn rcou(&mut self, outputs: &MotorOutputs) {
        self.channels(&fm::RCOU, |ch| {
            outputs.pwm_us.get(ch).map_or(0, |v| v.round() as u16)
        });
    }

    fn channels(&mut self, f: &kestrel_dataflash::Format, pulse: impl Fn(usize) -> u16) {
        let mut fields = [U(0); 15];
        fields[0] = self.t();
        for (ch, field) in fields[1..].iter_mut().enumerate() {
            *field = U(pulse(ch).into());
        }
        self.put(f, &fields);
    }

    fn ctun(&mut self) {
        let v = self.services.vehicle();
        let (st, p) = (v.status(), v.params());
        let max = v.max_thrust();
        let hover = p.get(Id::VehMass) * p.get(Id::VehGravity) / max;
        let baro = self.baro_height().unwrap_or(f64::NAN);
        let climb = v.nav().solution().climb_rate();
        let fields = [
            self.t(),
            F(v.pilot_input().throttle),
            F(1.0),
            F(st.thrust / max),
            F(hover),
            F(st.height_target.unwrap_or(f64::NAN)),
            F(st.height),
            F(baro),
            NONE,
            NONE,
            NONE,
            F(0.0),
            F(climb * 100.0),
        ];
        put(self.buf, &fm::CTUN, &fields);
        let terms = st.altitude_pid;
        let target = st.height_target.unwrap_or(f64::NAN);
        self.pid(&fm::PIDA, target, st.height, &terms, st.saturated);
    }

    fn baro_height(&self) -> Option<f64> {
        let pa = self.services.sensors().baro_pressure_pa?;
        let ground = self.services.vehicle().params().get(Id::Baro1GndPress);
        (ground > 0.0).then(|| crate::nav::baro_height(pa, ground))
    }

    fn baro(&mut self) {
        let Some(pa) = self.services.sensors().baro_pressure_pa else {
            return;
        };
        let fields = [
            self.t(),
            U(0),
            F(self.baro_height().unwrap_or(f64::NAN)),
            F(pa),
            F(0.0),
            NONE,
            U(self.now.0 / 1000),
            F(0.0),
            NONE,
            U(1),
        ];
        put(self.buf, &fm::BARO, &fields);
    }

    fn mag(&mut self) {
        let Some(m) = self.services.sensors().mag else {
            return;
        };
        let mg = m * 1000.0;
        let mut fields = [I(0); 13];
        fields[0] = self.t();
        fields[1] = U(0);
        fields[2] = F(mg.x);
        fields[3] = F(mg.y);
        fields[4] = F(mg.z);
        fields[11] = U(1);
        fields[12] = U(self.now.0 & u64::from(u32::MAX));
        self.put(&fm::MAG, &fields);
    }

    fn bat(&mut self) {
        let Some(r) = self.services.battery_reading() else {
            return;
        };
        let fields = [
            self.t(),
            U(0),
            F(r.voltage),
            NONE,
            F(r.current),
            F(r.consumed_mah),
            F(r.consumed_wh),
            F(0.0),
            NONE,
        ];
        put(self.buf, &fm::BAT, &fields);
    }

    pub fn gps(&mut self, g: &GpsSample) {
        let v = g.velocity_ned;
        let course = v.y.atan2(v.x).to_degrees().rem_euclid(360.0);
        let fields = [
            self.t(),
            U(0),
            U(g.fix as u64),
            U(g.time_of_week_ms.into()),
            U(g.week.into()),
            U(g.satellites.into()),
            F(g.hdop),
            F(g.latitude_deg),
            F(g.longitude_deg),
            F(g.altitude_msl_m),
            F(v.x.hypot(v.y)),
            F(course),
            F(v.z),
            NONE,
            U(1),
        ];
        put(self.buf, &fm::GPS, &fields);
    }

    pub fn pm(&mut self, w: &LoopWindow) {
        let rate = if w.mean_period_us > 0.0 {
            1e6 / w.mean_period_us
        } else {
            0.0
        };
        let mut fields = [U(0); 14];
        fields[0] = self.t();
        fields[1] = F(rate);
        fields[2] = U(w.overruns.into());
        fields[3] = U(w.loops.into());
        fields[4] = U(w.max_period_us);
        fields[6] = F(w.load * 1000.0);
        self.put(&fm::PM, &fields);
    }
}
