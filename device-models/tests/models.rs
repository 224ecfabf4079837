//! The models' datasheet behaviour seen from the bus, without the drivers: addresses,
//! auto-increment, conversion timing, FIFO filling, register side effects.

use embedded_hal::i2c::{ErrorKind, I2c, NoAcknowledgeSource};
use kestrel_device_models::hmc5883l::Hmc5883lModel;
use kestrel_device_models::mpu6050::Mpu6050Model;
use kestrel_device_models::ms5611::{Ms5611Model, prom_crc4};
use kestrel_device_models::pca9685::Pca9685Model;
use kestrel_device_models::qmc5883l::Qmc5883lModel;
use kestrel_device_models::{Bus, BusDevice, PhysicalState};

const NACK: ErrorKind = ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address);

fn at(t_us: u64) -> PhysicalState {
    PhysicalState {
        time_us: t_us,
        ..PhysicalState::default()
    }
}

#[test]
fn each_model_acknowledges_only_its_own_address() {
    let mut b = [0u8; 1];
    assert_eq!(
        Mpu6050Model::new(0x68).write_read(0x69, &[0x75], &mut b),
        Err(NACK)
    );
    assert_eq!(Ms5611Model::new(0x77).write(0x76, &[0x1E]), Err(NACK));
    assert_eq!(Hmc5883lModel::new().read(0x1F, &mut b), Err(NACK));
    assert_eq!(Qmc5883lModel::new().write(0x0C, &[0x09, 0x1D]), Err(NACK));
    assert_eq!(
        Pca9685Model::new(0x40).write(0x70, &[0x00, 0x20]),
        Err(NACK)
    );
    let mut m = Mpu6050Model::new(0x68);
    m.write_read(0x68, &[0x75], &mut b).unwrap();
    assert_eq!(b, [0x68]);
}

#[test]
fn mpu6050_wakes_from_reset_asleep_and_bursts_the_data_registers() {
    let mut m = Mpu6050Model::new(0x68);
    let mut b = [0u8; 14];
    assert!(m.asleep(), "power-on SLEEP");
    m.advance(&PhysicalState {
        specific_force_mps2: [0.0, 9.80665, 0.0],
        ..at(5000)
    });
    m.write_read(0x68, &[0x3B], &mut b).unwrap();
    assert_eq!(b, [0; 14], "asleep: nothing sampled");
    m.write(0x68, &[0x6B, 0x01]).unwrap();
    m.write(0x68, &[0x1C, 0x10]).unwrap(); // ±8 g
    m.advance(&PhysicalState {
        specific_force_mps2: [0.0, 9.80665, 0.0],
        ..at(10_000)
    });
    m.write_read(0x68, &[0x3B], &mut b).unwrap();
    // Auto-increment: accel Y (0x3D..0x3E) at 4096 LSB/g, temperature at 0x41.
    assert_eq!(i16::from_be_bytes([b[2], b[3]]), 4096);
    assert_eq!(
        i16::from_be_bytes([b[6], b[7]]),
        ((15.0 - 36.53) * 340.0f64).round() as i16
    );
}

#[test]
fn mpu6050_fifo_fills_at_the_sample_rate_and_overflows() {
    let mut m = Mpu6050Model::new(0x68);
    m.write(0x68, &[0x6B, 0x01]).unwrap();
    m.write(0x68, &[0x19, 0x01, 0x02]).unwrap(); // SMPLRT_DIV 1, DLPF 2: 500 Hz
    m.write(0x68, &[0x23, 0x78]).unwrap();
    m.write(0x68, &[0x38, 0x10]).unwrap();
    m.write(0x68, &[0x6A, 0x40]).unwrap();
    assert_eq!(m.sample_rate_hz(), 500.0);
    m.advance(&at(20_000));
    let mut count = [0u8; 2];
    m.write_read(0x68, &[0x72], &mut count).unwrap();
    assert_eq!(u16::from_be_bytes(count), 10 * 12);
    // FIFO_R_W does not move the pointer: a 24-byte burst pops two samples.
    let mut two = [0u8; 24];
    m.write_read(0x68, &[0x74], &mut two).unwrap();
    assert_eq!(m.fifo_len(), 8 * 12);
    assert_eq!(
        &two[4..6],
        &two[16..18],
        "accel Z of two samples of one state"
    );
    let mut status = [0u8; 1];
    m.write_read(0x68, &[0x3A], &mut status).unwrap();
    assert_eq!(status[0] & 0x10, 0);
    // 0.2 s: 100 samples, 1200 bytes: the oldest are overwritten and FIFO_OFLOW is raised.
    m.advance(&at(220_000));
    assert_eq!(m.fifo_len(), 1024);
    m.write_read(0x68, &[0x3A], &mut status).unwrap();
    assert_eq!(status[0] & 0x10, 0x10);
    m.write_read(0x68, &[0x3A], &mut status).unwrap();
    assert_eq!(status[0], 0, "INT_STATUS clears on read");
}

#[test]
fn ms5611_adc_reads_zero_before_the_conversion_time_and_once_after() {
    let mut m = Ms5611Model::new(0x77);
    m.advance(&at(1_000));
    m.write(0x77, &[0x48]).unwrap(); // D1 at OSR 4096: 9.04 ms
    let mut adc = [0xFFu8; 3];
    m.advance(&at(9_000));
    m.write_read(0x77, &[0x00], &mut adc).unwrap();
    assert_eq!(adc, [0, 0, 0], "8 ms into a 9.04 ms conversion");
    m.advance(&at(10_040));
    m.write_read(0x77, &[0x00], &mut adc).unwrap();
    assert_ne!(adc, [0, 0, 0]);
    m.write_read(0x77, &[0x00], &mut adc).unwrap();
    assert_eq!(adc, [0, 0, 0], "a result is read once");
    // OSR 256 is done in 0.6 ms.
    m.write(0x77, &[0x50]).unwrap();
    m.advance(&at(10_640));
    m.write_read(0x77, &[0x00], &mut adc).unwrap();
    assert_ne!(adc, [0, 0, 0]);
}

#[test]
fn ms5611_prom_carries_a_valid_crc4() {
    // AN520's own example PROM has CRC 0xB.
    assert_eq!(
        prom_crc4(&[
            0x3132, 0x3334, 0x3536, 0x3738, 0x3940, 0x4142, 0x4344, 0x4500
        ]),
        0xB
    );
    let mut m = Ms5611Model::new(0x77);
    let mut prom = [0u16; 8];
    for (i, w) in prom.iter_mut().enumerate() {
        let mut b = [0u8; 2];
        m.write_read(0x77, &[0xA0 + 2 * i as u8], &mut b).unwrap();
        *w = u16::from_be_bytes(b);
    }
    assert_eq!(&prom, m.prom());
    assert_eq!(prom[1..7], [40127, 36924, 23317, 23282, 33464, 28312]);
    assert_eq!(prom_crc4(&prom), (prom[7] & 0xF) as u8);
}

#[test]
fn pca9685_prescale_only_while_asleep_and_auto_increment() {
    let mut p = Pca9685Model::new(0x40);
    assert_eq!(p.prescale(), 30, "power-on 200 Hz");
    p.write(0x40, &[0x00, 0x20]).unwrap(); // wake, AI
    p.write(0x40, &[0xFE, 121]).unwrap();
    assert_eq!(p.prescale(), 30, "ignored while the oscillator runs");
    p.write(0x40, &[0x00, 0x30]).unwrap();
    p.write(0x40, &[0xFE, 121]).unwrap();
    p.write(0x40, &[0x00, 0xA0]).unwrap(); // wake and RESTART (it ran before the sleep)
    assert_eq!(p.prescale(), 121);
    // Channel 1 ON=0, OFF=307 counts at 50.03 Hz (19988 µs/4096 each): 1498 µs.
    p.write(0x40, &[0x0A, 0, 0, 0x33, 0x01]).unwrap();
    let w = p.pulse_width_us(1);
    assert!(
        (w - 307.0 * 1e6 / p.frequency_hz() / 4096.0).abs() < 1e-9,
        "{w}"
    );
    // Without AI every byte lands on the same register.
    p.write(0x40, &[0x00, 0x00]).unwrap();
    p.write(0x40, &[0x0E, 0x10, 0x20, 0x30]).unwrap();
    let mut b = [0u8; 1];
    p.write_read(0x40, &[0x0E], &mut b).unwrap();
    assert_eq!(b, [0x30]);
}

#[test]
fn pca9685_restart_is_needed_after_sleep_while_running() {
    let mut p = Pca9685Model::new(0x40);
    p.write(0x40, &[0x00, 0x20]).unwrap();
    p.write(0x40, &[0x06, 0, 0, 0x00, 0x02]).unwrap();
    assert!(p.pulse_width_us(0) > 0.0);
    p.write(0x40, &[0x00, 0x30]).unwrap();
    let mut mode1 = [0u8; 1];
    p.write_read(0x40, &[0x00], &mut mode1).unwrap();
    assert_eq!(
        mode1[0] & 0x80,
        0x80,
        "RESTART set by sleeping while running"
    );
    assert_eq!(p.pulse_width_us(0), 0.0);
    p.write(0x40, &[0x00, 0x20]).unwrap();
    assert_eq!(p.pulse_width_us(0), 0.0, "awake but not restarted");
    p.write(0x40, &[0x00, 0xA0]).unwrap();
    assert!(p.pulse_width_us(0) > 0.0);
    p.write_read(0x40, &[0x00], &mut mode1).unwrap();
    assert_eq!(mode1[0], 0x20, "RESTART clears itself");
}

#[test]
fn hmc5883l_holds_new_data_until_all_six_were_read() {
    let mut h = Hmc5883lModel::new();
    h.write(0x1E, &[0x00, 0x18, 0x20, 0x00]).unwrap(); // 75 Hz, 1.3 Ga, continuous
    h.advance(&PhysicalState {
        magnetic_field_gauss: [0.1, 0.0, 0.0],
        ..at(20_000)
    });
    let mut two = [0u8; 2];
    h.write_read(0x1E, &[0x03], &mut two).unwrap();
    assert_eq!(i16::from_be_bytes(two), 109);
    h.advance(&PhysicalState {
        magnetic_field_gauss: [0.2, 0.0, 0.0],
        ..at(40_000)
    });
    // Locked: the rest of the first set, then the held-back set.
    let mut rest = [0u8; 4];
    h.read(0x1E, &mut rest).unwrap();
    let mut again = [0u8; 6];
    h.write_read(0x1E, &[0x03], &mut again).unwrap();
    assert_eq!(i16::from_be_bytes([again[0], again[1]]), 218);
}

#[test]
fn qmc5883l_pointer_rolls_over_with_rol_pnt() {
    let mut q = Qmc5883lModel::new();
    q.write(0x0D, &[0x0A, 0x40]).unwrap();
    q.write(0x0D, &[0x09, 0x1D]).unwrap();
    q.advance(&PhysicalState {
        magnetic_field_gauss: [0.5, 0.0, 0.0],
        ..at(10_000)
    });
    // Six data bytes, status, then back to X LSB.
    let mut b = [0u8; 9];
    q.write_read(0x0D, &[0x00], &mut b).unwrap();
    assert_eq!(i16::from_le_bytes([b[0], b[1]]), 1500);
    assert_eq!(b[7..9], b[0..2]);
}

#[test]
fn bus_finds_devices_by_address_and_gates_the_bypass() {
    let (mut bus, gy86) = Bus::gy86();
    let mut id = [0u8; 3];
    assert_eq!(bus.write_read(0x1E, &[0x0A], &mut id), Err(NACK));
    bus.write(0x68, &[0x37, 0x02]).unwrap();
    bus.write_read(0x1E, &[0x0A], &mut id).unwrap();
    assert_eq!(&id, b"H43");
    assert!(bus.device(gy86.mpu6050).bypass_enabled());
    assert_eq!(bus.write(0x40, &[0x00]), Err(NACK));
    let mut word = [0u8; 2];
    bus.write_read(0x77, &[0xA2], &mut word).unwrap();
    assert_eq!(u16::from_be_bytes(word), 40127);
}
