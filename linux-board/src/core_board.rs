//! The Linux board as the flight loop's [`autopilot_core::board::Board`]: a [`BoardSample`]
//! turned into the core's [`Sample`] ([`sample_of`]), and [`Paced`], which waits on the
//! board's monotonic clock until the next loop period is due (absolute deadlines, so the
//! loop does not drift by the time each step takes).

use autopilot_core::board::{self as core_board, Reading, Sample};
use autopilot_core::mav::pilot::{CHANNELS, RcInput};
use autopilot_core::mav::telemetry::Power;
use autopilot_core::{GpsFixType, GpsSample, Micros, MotorOutputs, SensorInputs};
use embedded_hal::i2c::I2c;
use kestrel_drivers::ubx::{FixType, NavPvt};
use nalgebra::Vector3;

use crate::board::{Board, BoardError, BoardSample, ByteSource};
use crate::pacer::{Pacer, monotonic_ns};

/// How long a u-blox solution is old when its NAV-PVT arrives: ArduPilot's lag for an M8
/// (`AP_GPS_UBLOX::get_lag`, 120 ms), which `GPS_DELAY_MS` 0 leaves in use. Told 0, the core
/// fused every fix as the frame's position now, 120 ms ahead of where it was measured: over
/// `--hw-sim` the hover's height moved 0.40 m in 2 s (0.22-0.26 m told the lag) and the steps
/// settled 0.06 s later (docs/boards.md, "Known").
pub const UBLOX_LAG_S: f64 = 0.12;

/// The core's GPS sample of a NAV-PVT. NAV-PVT carries no week number (the core only orders
/// epochs by it: week 0 throughout a run keeps the order within the week) and one PDOP, given
/// as both HDOP and VDOP. Dead reckoning and time-only solutions are no fix to the core.
pub fn gps_of(p: &NavPvt) -> GpsSample {
    let fix = match p.fix {
        FixType::Fix3D | FixType::GnssDeadReckoning if p.fix_ok => GpsFixType::Fix3d,
        FixType::Fix2D if p.fix_ok => GpsFixType::Fix2d,
        _ => GpsFixType::NoFix,
    };
    GpsSample {
        fix,
        latitude_deg: p.latitude_deg,
        longitude_deg: p.longitude_deg,
        altitude_msl_m: p.height_msl_m,
        velocity_ned: Vector3::from(p.velocity_ned_mps),
        satellites: p.num_sv,
        hdop: p.pdop,
        vdop: p.pdop,
        horizontal_accuracy_m: p.h_acc_m,
        vertical_accuracy_m: p.v_acc_m,
        speed_accuracy_mps: p.s_acc_mps,
        week: 0,
        time_of_week_ms: p.itow_ms,
        delay_s: UBLOX_LAG_S,
    }
}

/// The core's sample of what the board read. `gps` is the last NAV-PVT held (the core wants
/// the latest epoch every step, told new by its time of week); the receiver's loss, whatever
/// its reason, is the core's pilot input lost.
pub fn sample_of(b: &BoardSample, gps: Option<GpsSample>) -> Sample {
    let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
    let pilot = b.rc.map(|rc| match rc {
        Ok(ch) => {
            let mut us = [0u16; CHANNELS];
            for (d, s) in us.iter_mut().zip(ch.us.iter().take(ch.count as usize)) {
                *d = *s;
            }
            RcInput::Channels(us)
        }
        Err(_) => RcInput::Lost,
    });
    Sample {
        time: Micros(b.time_us),
        sensors: SensorInputs {
            gyro: b.imu.map(|i| v(i.gyro_rads)),
            accel: b.imu.map(|i| v(i.accel_mps2)),
            mag: b.mag_gauss.map(v),
            baro_pressure_pa: b.baro.map(|p| p.pressure_pa),
            baro_delay_s: b.baro.map_or(0.0, |p| p.age_s),
            gps,
            truth: None,
        },
        power: b.battery.map(|p| Power {
            voltage: p.bus_volts,
            current: p.current_amps,
        }),
        pilot,
    }
}

/// The board, read once per loop period on the monotonic clock ([`Pacer`]).
pub struct Paced<I: I2c, U: ByteSource> {
    board: Board<I, U>,
    pacer: Pacer,
    period_us: u64,
    gps: Option<GpsSample>,
}

impl<I: I2c, U: ByteSource> Paced<I, U> {
    /// Reads `board` every `1/rate_hz`, but never faster than its IMU samples (a read between
    /// two FIFO samples would find nothing).
    pub fn new(board: Board<I, U>, rate_hz: u16) -> Paced<I, U> {
        let loop_us = 1e6 / f64::from(rate_hz.max(1));
        let period_us = loop_us.max(board.imu_period_us()).round().max(1.0) as u64;
        Paced {
            board,
            pacer: Pacer::new(period_us),
            period_us,
            gps: None,
        }
    }

    /// The loop period, µs.
    pub fn period_us(&self) -> u64 {
        self.period_us
    }

    /// Deadlines that had already passed when the loop came to wait for them.
    pub fn overruns(&self) -> u64 {
        self.pacer.overruns()
    }

    /// The board underneath.
    pub fn board_mut(&mut self) -> &mut Board<I, U> {
        &mut self.board
    }

    fn now_us(&self) -> u64 {
        monotonic_ns() / 1000
    }

    /// Sleeps to the next deadline; the sample's time is the deadline, or now if later.
    fn wait(&mut self) -> u64 {
        let tick = self.pacer.wait();
        (tick.deadline_ns / 1000).max(self.now_us())
    }
}

impl<I: I2c, U: ByteSource> core_board::Board for Paced<I, U> {
    type Error = BoardError;

    fn monotonic(&mut self) -> Micros {
        Micros(self.now_us())
    }

    fn read(&mut self) -> Result<Reading, BoardError> {
        let t = self.wait();
        Ok(reading_of(&self.board.read(t), &mut self.gps))
    }

    fn write_motors(&mut self, out: &MotorOutputs) -> Result<(), BoardError> {
        self.board.write_motors(&out.pwm_us)
    }

    fn motors_off(&mut self) -> Result<(), BoardError> {
        self.board.motors_off()
    }

    fn source(&self) -> String {
        format!("{:?}", self.board)
    }

    fn take_complaint(&mut self) -> Option<String> {
        self.board.take_complaint()
    }
}

/// One board read as the loop's reading: no IMU sample is no sample at all (the core steps
/// on the IMU); a new NAV-PVT replaces the held one.
pub fn reading_of(b: &BoardSample, gps: &mut Option<GpsSample>) -> Reading {
    if let Some(p) = &b.gps {
        *gps = Some(gps_of(p));
    }
    if b.imu.is_none() {
        return Reading::Silent;
    }
    Reading::Sample(sample_of(b, *gps))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::{BaroReading, ImuReading};
    use kestrel_drivers::ina2xx::BatteryReading;
    use kestrel_drivers::sbus::{LostReason, PilotInputLost, RcChannels};
    use std::time::{Duration, Instant};

    fn pvt(itow_ms: u32, fix: FixType, fix_ok: bool) -> NavPvt {
        NavPvt {
            itow_ms,
            fix,
            fix_ok,
            num_sv: 11,
            latitude_deg: -35.36,
            longitude_deg: 149.16,
            height_ellipsoid_m: 600.0,
            height_msl_m: 584.0,
            velocity_ned_mps: [1.0, -2.0, 0.5],
            h_acc_m: 0.9,
            v_acc_m: 1.4,
            s_acc_mps: 0.2,
            pdop: 1.3,
        }
    }

    fn board_sample() -> BoardSample {
        BoardSample {
            time_us: 2_500,
            imu: Some(ImuReading {
                gyro_rads: [0.1, -0.2, 0.3],
                accel_mps2: [0.0, 0.5, -9.8],
                samples: 3,
            }),
            baro: Some(BaroReading {
                pressure_pa: 100_900.0,
                temperature_c: 21.0,
                age_s: 0.0125,
            }),
            mag_gauss: Some([0.2, 0.01, 0.45]),
            gps: None,
            battery: Some(BatteryReading {
                bus_volts: 12.4,
                shunt_volts: 0.0105,
                current_amps: 10.5,
                power_watts: 130.2,
            }),
            rc: Some(Ok(RcChannels {
                us: {
                    let mut us = [0; 18];
                    us[..16].copy_from_slice(&[1500; 16]);
                    us[2] = 1000;
                    us
                },
                count: 16,
            })),
        }
    }

    #[test]
    fn every_sensor_reaches_the_core_in_its_units_and_rc_channels_in_us() {
        let Reading::Sample(s) = reading_of(&board_sample(), &mut None) else {
            panic!("an IMU sample is a sample")
        };
        assert_eq!(s.time, Micros(2_500));
        assert_eq!(s.sensors.gyro, Some(Vector3::new(0.1, -0.2, 0.3)));
        assert_eq!(s.sensors.accel, Some(Vector3::new(0.0, 0.5, -9.8)));
        assert_eq!(s.sensors.mag, Some(Vector3::new(0.2, 0.01, 0.45)));
        assert_eq!(s.sensors.baro_pressure_pa, Some(100_900.0));
        assert_eq!(s.sensors.baro_delay_s, 0.0125);
        assert_eq!(
            s.power,
            Some(Power {
                voltage: 12.4,
                current: 10.5
            })
        );
        let Some(RcInput::Channels(ch)) = s.pilot else {
            panic!("channels")
        };
        assert_eq!((ch[0], ch[2], ch[15], ch[16]), (1500, 1000, 1500, 0));
    }

    #[test]
    fn a_lost_receiver_is_the_cores_pilot_input_lost_and_no_receiver_is_none() {
        let mut b = board_sample();
        for reason in [
            LostReason::ReceiverFailsafe,
            LostReason::NeverReceived,
            LostReason::Timeout { silent_us: 600_000 },
        ] {
            b.rc = Some(Err(PilotInputLost {
                device: "SBUS",
                reason,
            }));
            assert_eq!(sample_of(&b, None).pilot, Some(RcInput::Lost));
        }
        b.rc = None;
        assert_eq!(sample_of(&b, None).pilot, None);
    }

    #[test]
    fn no_imu_sample_is_silence_but_a_gps_epoch_in_it_is_held_for_the_next() {
        let mut gps = None;
        let mut b = board_sample();
        b.imu = None;
        b.gps = Some(pvt(86_400_000, FixType::Fix3D, true));
        assert_eq!(reading_of(&b, &mut gps), Reading::Silent);
        let b = board_sample();
        let Reading::Sample(s) = reading_of(&b, &mut gps) else {
            panic!("a sample")
        };
        let g = s.sensors.gps.expect("the held epoch");
        // The core fuses the fix where the frame was when it was measured, not now.
        assert_eq!(g.delay_s, UBLOX_LAG_S);
        assert_eq!(g.fix, GpsFixType::Fix3d);
        assert_eq!(g.time_of_week_ms, 86_400_000);
        assert_eq!((g.altitude_msl_m, g.satellites), (584.0, 11));
        assert_eq!(g.velocity_ned, Vector3::new(1.0, -2.0, 0.5));
    }

    #[test]
    fn a_fix_the_receiver_does_not_vouch_for_is_no_fix() {
        assert_eq!(
            gps_of(&pvt(0, FixType::Fix3D, false)).fix,
            GpsFixType::NoFix
        );
        assert_eq!(
            gps_of(&pvt(0, FixType::TimeOnly, true)).fix,
            GpsFixType::NoFix
        );
        assert_eq!(gps_of(&pvt(0, FixType::Fix2D, true)).fix, GpsFixType::Fix2d);
    }

    /// The shipped board over the device models, the models held at `t_us`.
    fn paced_rig(
        rate_hz: u16,
    ) -> (
        Paced<kestrel_device_models::SharedBus, crate::board::ByteQueue>,
        kestrel_device_models::SharedBus,
        kestrel_device_models::Slot<kestrel_device_models::pca9685::Pca9685Model>,
    ) {
        use kestrel_device_models::ina2xx::{Chip, Ina2xxModel};
        use kestrel_device_models::pca9685::Pca9685Model;
        let (mut bus, _) = kestrel_device_models::Bus::gy86();
        let pca = bus.attach(Pca9685Model::new(0x40));
        bus.attach(Ina2xxModel::new(Chip::Ina226, 0x41, 0.001));
        let bus = bus.shared();
        let text = include_str!("../../boards/gy86-pca9685.toml");
        let config =
            crate::BoardConfig::parse(std::path::Path::new("boards/gy86-pca9685.toml"), text)
                .unwrap();
        let mut platform = crate::board::SimPlatform {
            buses: std::collections::HashMap::from([(config.i2c.clone(), bus.clone())]),
            uarts: [
                config.rc.as_ref().unwrap().uart.clone(),
                config.gps.as_ref().unwrap().uart.clone(),
            ]
            .into_iter()
            .map(|p| (p, crate::board::ByteQueue::default()))
            .collect(),
            sysfs_root: None,
        };
        let board = Board::open(&config, &mut platform).unwrap();
        (Paced::new(board, rate_hz), bus, pca)
    }

    #[test]
    fn paced_reads_wait_a_period_each_and_an_empty_fifo_is_silence() {
        // The deadline grid itself (no drift, late steps, resyncs) is `pacer::Schedule`'s,
        // tested on handed-in times; on the real clock only what load cannot break is checked.
        use autopilot_core::board::Board as _;
        let (mut paced, _bus, _) = paced_rig(400);
        assert_eq!(paced.period_us(), 2_500);
        let t0 = Instant::now();
        for _ in 0..40 {
            // The models stand still: the FIFO never fills, so each read is silence.
            assert_eq!(paced.read().unwrap(), Reading::Silent);
        }
        // 40 deadlines one period apart from the first: never sooner than 97.5 ms.
        assert!(
            t0.elapsed() >= Duration::from_micros(97_500),
            "{:?}",
            t0.elapsed()
        );
    }

    #[test]
    fn a_step_that_overran_skips_the_missed_periods_instead_of_a_burst() {
        use autopilot_core::board::Board as _;
        let (mut paced, _bus, _) = paced_rig(400);
        paced.read().unwrap();
        std::thread::sleep(Duration::from_millis(12));
        // The first read after the stall runs at once (its deadline passed), on the grid
        // moved past the missed periods; the next waits a whole period, not catching up.
        paced.read().unwrap();
        paced.read().unwrap();
        let t0 = Instant::now();
        paced.read().unwrap();
        assert!(
            t0.elapsed() >= Duration::from_micros(2_000),
            "{:?}",
            t0.elapsed()
        );
        assert!(paced.overruns() >= 1, "{}", paced.overruns());
    }

    #[test]
    fn motors_go_through_the_channel_map_and_off_through_the_adapter() {
        use autopilot_core::board::Board as _;
        let (mut paced, bus, pca) = paced_rig(400);
        paced
            .write_motors(&MotorOutputs {
                pwm_us: [1100.0, 1200.0, 1300.0, 1400.0],
            })
            .unwrap();
        let w = bus.lock().device(pca).pulse_widths_us();
        for (got, want) in w[..4].iter().zip([1100.0, 1200.0, 1300.0, 1400.0]) {
            assert!((got - want).abs() < 0.7, "{w:?}");
        }
        paced.motors_off().unwrap();
        assert_eq!(bus.lock().device(pca).pulse_widths_us()[..4], [0.0; 4]);
    }
}
