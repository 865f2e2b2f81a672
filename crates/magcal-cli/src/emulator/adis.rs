//! The emulated ADIS16480 behind the Bus Pirate: a page-based register
//! file with pipelined SPI semantics, a magnetometer fed by the core's
//! simulator through the device's own correction (the assumed equation of
//! [`RegisterCodes::apply`]), and the flash counter.

use nalgebra::Vector3;

use crate::device::adis16480::{self, Reg, regs};
use crate::device::correction::RegisterCodes;
use crate::emulator::Scenario;

/// Pages of the register file (the ADIS16480 has 0x00–0x0C).
const PAGES: usize = 13;

/// The emulated part's firmware revision (BCD 1.06).
pub const FIRM_REV: u16 = 0x0106;
/// The emulated firmware month/day (BCD 04-12).
pub const FIRM_DM: u16 = 0x0412;
/// The emulated firmware year (BCD 2025).
pub const FIRM_Y: u16 = 0x2025;
/// FLSHCNT of a new emulated part.
pub const INITIAL_FLASH_COUNT: u32 = 3;

/// What a read of SYS_E_FLAG did to the sample schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Latch {
    /// No new sample was due.
    None,
    /// Sample `k` (of the scenario) is now in the output registers.
    New(u64),
    /// The next sample would be number `n + 1`: the scripted disconnect.
    Disconnect,
}

/// Options of the emulated part.
#[derive(Debug, Clone, PartialEq)]
pub struct AdisOptions {
    /// PROD_ID it reports.
    pub prod_id: u16,
    /// Make every flash update fail (SYS_E_FLAG bit 6, FLSHCNT unchanged).
    pub flash_fails: bool,
    /// Disconnect when the host asks for more than this many samples.
    pub disconnect_after: Option<u64>,
    /// Drop samples the host is too late for, as the real part does
    /// (setting the overrun bit), instead of delaying them.
    pub drop_late: bool,
}

impl Default for AdisOptions {
    fn default() -> Self {
        AdisOptions {
            prod_id: adis16480::PROD_ID_ADIS16480,
            flash_fails: false,
            disconnect_after: None,
            drop_late: false,
        }
    }
}

/// The emulated ADIS16480.
#[derive(Debug)]
pub struct AdisModel {
    scenario: Scenario,
    opts: AdisOptions,
    regs: [[u16; 64]; PAGES],
    page: u8,
    out: u16,
    flags: u16,
    flash: RegisterCodes,
    flash_count: u32,
    t0: Option<f64>,
    next: u64,
    delivered: u64,
}

impl AdisModel {
    /// A part playing `scenario`, with its correction registers at the
    /// factory default (zero).
    pub fn new(scenario: Scenario, opts: AdisOptions, serial: u16) -> Self {
        let mut m = AdisModel {
            scenario,
            opts,
            regs: [[0; 64]; PAGES],
            page: 0,
            out: 0,
            flags: 0,
            flash: RegisterCodes::IDENTITY,
            flash_count: INITIAL_FLASH_COUNT,
            t0: None,
            next: 0,
            delivered: 0,
        };
        m.set(regs::PROD_ID, m.opts.prod_id);
        m.set(regs::FIRM_REV, FIRM_REV);
        m.set(regs::FIRM_DM, FIRM_DM);
        m.set(regs::FIRM_Y, FIRM_Y);
        m.set(regs::SERIAL_NUM, serial);
        m.sync_flash_count();
        m
    }

    fn set(&mut self, r: Reg, v: u16) {
        self.regs[usize::from(r.page)][usize::from(r.addr / 2)] = v;
    }

    fn get(&self, r: Reg) -> u16 {
        self.regs[usize::from(r.page)][usize::from(r.addr / 2)]
    }

    fn sync_flash_count(&mut self) {
        self.set(regs::FLSHCNT_LOW, self.flash_count as u16);
        self.set(regs::FLSHCNT_HIGH, (self.flash_count >> 16) as u16);
    }

    /// The 12 correction registers as they are now.
    pub fn codes(&self) -> RegisterCodes {
        let mut w = [0u16; 12];
        for (v, r) in w.iter_mut().zip(regs::CORRECTION) {
            *v = self.get(r);
        }
        RegisterCodes::from_words(&w)
    }

    /// The codes saved in flash.
    pub fn flash_codes(&self) -> RegisterCodes {
        self.flash
    }

    /// FLSHCNT.
    pub fn flash_count(&self) -> u32 {
        self.flash_count
    }

    /// The scenario it plays.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Samples delivered (latched at a SYS_E_FLAG read) so far.
    pub fn delivered(&self) -> u64 {
        self.delivered
    }

    /// A new host session (the Bus Pirate left its user terminal for
    /// binary mode): the motion script starts again at the first poll. A
    /// resynchronisation, which goes from SPI to bitbang mode and back
    /// without the terminal, does not restart it.
    pub fn restart_script(&mut self) {
        self.t0 = None;
        self.next = 0;
    }

    /// The word the part will shift out during the next frame.
    pub fn peek_out(&self) -> u16 {
        self.out
    }

    /// One 16-bit frame at time `now` (seconds, any origin): returns the
    /// MISO word (the answer to the previous frame's request) and carries
    /// out `mosi`.
    pub fn frame(&mut self, mosi: u16, now: f64) -> (u16, Latch) {
        let miso = self.out;
        let addr = ((mosi >> 8) & 0x7F) as u8;
        let mut latch = Latch::None;
        if mosi & 0x8000 != 0 {
            self.write_byte(addr, (mosi & 0xFF) as u8);
            self.out = 0;
        } else {
            let a = addr & 0x7E;
            self.out = if a == 0 {
                u16::from(self.page)
            } else if self.page == 0 && a == regs::SYS_E_FLAG.addr {
                latch = self.poll(now);
                if latch == Latch::Disconnect {
                    return (miso, latch);
                }
                std::mem::take(&mut self.flags)
            } else if usize::from(self.page) < PAGES {
                self.regs[usize::from(self.page)][usize::from(a / 2)]
            } else {
                0
            };
        }
        (miso, latch)
    }

    /// A read of SYS_E_FLAG: latches the next sample if it is due.
    fn poll(&mut self, now: f64) -> Latch {
        let rate = self.scenario.rate_hz();
        let t0 = *self.t0.get_or_insert(now);
        let elapsed = (now - t0).max(0.0);
        let due = (elapsed * rate).floor() as u64;
        if due < self.next {
            return Latch::None;
        }
        if let Some(n) = self.opts.disconnect_after
            && self.delivered >= n
        {
            return Latch::Disconnect;
        }
        let k = if self.opts.drop_late {
            if due > self.next {
                self.flags |= adis16480::FLAG_OVERRUN;
            }
            due
        } else {
            self.next
        };
        self.next = k + 1;
        self.delivered += 1;
        self.latch_sample(k);
        self.flags |= adis16480::FLAG_NEW_MAG;
        Latch::New(k)
    }

    /// Puts scenario sample `k` into the output registers: the
    /// magnetometer through the device correction, quantised to the i16
    /// LSB of 0.1 mgauss; accelerometer and gyro as 32-bit values.
    fn latch_sample(&mut self, k: u64) {
        let s = self.scenario.sample(k);
        let out = self.codes().apply(&Vector3::from(s.mag_gauss));
        if out.iter().any(|v| v.abs() > 2.5) {
            self.flags |= adis16480::FLAG_OVER_RANGE;
        }
        let w =
            adis16480::SampleWords::from_physical(out.into(), s.accel_g, s.gyro_rad_s, k as u16);
        use regs::*;
        for (r, v) in [X_MAGN_OUT, Y_MAGN_OUT, Z_MAGN_OUT].into_iter().zip(w.magn) {
            self.set(r, v);
        }
        let pairs = [
            (X_ACCL_LOW, X_ACCL_OUT, w.accel[0]),
            (Y_ACCL_LOW, Y_ACCL_OUT, w.accel[1]),
            (Z_ACCL_LOW, Z_ACCL_OUT, w.accel[2]),
            (X_GYRO_LOW, X_GYRO_OUT, w.gyro[0]),
            (Y_GYRO_LOW, Y_GYRO_OUT, w.gyro[1]),
            (Z_GYRO_LOW, Z_GYRO_OUT, w.gyro[2]),
        ];
        for (lo, hi, [l, h]) in pairs {
            self.set(lo, l);
            self.set(hi, h);
        }
        let temp = ((s.temp_c - adis16480::TEMP_OFFSET_C) / adis16480::TEMP_LSB_C).round() as i16;
        self.set(TEMP_OUT, temp as u16);
        self.set(SEQ_CNT, w.seq_cnt);
    }

    fn write_byte(&mut self, addr: u8, byte: u8) {
        if addr == 0 {
            self.page = byte;
            return;
        }
        let (p, a) = (self.page, addr & 0x7E);
        let writable = match p {
            2 => (regs::HARD_IRON_X.addr..=regs::SOFT_IRON_S33.addr).contains(&a),
            3 => a == regs::DEC_RATE.addr,
            _ => false,
        };
        if p == 3 && a == regs::GLOB_CMD.addr && addr % 2 == 0 {
            self.command(byte);
            return;
        }
        if !writable {
            return;
        }
        let slot = &mut self.regs[usize::from(p)][usize::from(a / 2)];
        *slot = if addr % 2 == 0 {
            (*slot & 0xFF00) | u16::from(byte)
        } else {
            (*slot & 0x00FF) | u16::from(byte) << 8
        };
        if p == 3 && a == regs::DEC_RATE.addr {
            *slot &= 0x07FF;
        }
    }

    fn command(&mut self, byte: u8) {
        if byte & adis16480::GLOB_CMD_FLASH_UPDATE != 0 {
            if self.opts.flash_fails {
                self.flags |= adis16480::FLAG_FLASH_FAILED;
            } else {
                self.flash = self.codes();
                self.flash_count += 1;
                self.sync_flash_count();
            }
        }
        if byte & (1 << 6) != 0 {
            // factory restore: the correction back to zero
            for r in regs::CORRECTION {
                self.set(r, 0);
            }
        }
        if byte & adis16480::GLOB_CMD_SOFTWARE_RESET != 0 {
            let w = self.flash.words();
            for (r, v) in regs::CORRECTION.into_iter().zip(w) {
                self.set(r, v);
            }
            self.page = 0;
            self.out = 0;
        }
    }
}

/// The model's scripted disconnect, seen through [`ModelBus`].
#[derive(Debug, thiserror::Error)]
#[error("the emulated part disconnected")]
pub struct ModelGone;

/// A [`FrameBus`](crate::device::bus::FrameBus) straight into an
/// [`AdisModel`], at a time the caller sets: the driver against the
/// emulated part with no Bus Pirate and no pty (used by `magcal write
/// --dry-run` and the tests).
#[derive(Debug)]
pub struct ModelBus {
    /// The part.
    pub m: AdisModel,
    /// The time of the next frames, seconds.
    pub now: f64,
}

impl crate::device::bus::FrameBus for ModelBus {
    type Error = ModelGone;

    fn transfer(&mut self, f: u16) -> Result<u16, ModelGone> {
        match self.m.frame(f, self.now) {
            (_, Latch::Disconnect) => Err(ModelGone),
            (w, _) => Ok(w),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::adis16480::{Adis16480, SampleWords};

    fn model(opts: AdisOptions) -> ModelBus {
        let s = Scenario::new(7, 100.0, Some(400), None).unwrap();
        ModelBus {
            m: AdisModel::new(s, opts, 0x0042),
            now: 0.0,
        }
    }

    #[test]
    fn driver_reads_identity_and_samples_on_schedule() {
        let mut d = Adis16480::new(model(AdisOptions::default()));
        let id = d.identify().unwrap();
        assert_eq!((id.prod_id, id.serial), (0x4060, 0x0042));
        assert_eq!(id.firmware(), "1.06 (2025-04-12)");
        let s = d.read_sample().unwrap();
        assert!(s.is_fresh());
        assert_eq!(s.seq_cnt, 0);
        // same time: nothing new
        assert!(!d.read_sample().unwrap().is_fresh());
        d.bus_mut().now = 0.0101;
        let s2 = d.read_sample().unwrap();
        assert!(s2.is_fresh());
        assert_eq!(s2.seq_cnt, 1);
        // lossless: far later, the next sample is 2, not 500
        d.bus_mut().now = 5.0;
        assert_eq!(d.read_sample().unwrap().seq_cnt, 2);
        let g = d.bus_mut().m.scenario().sample(0);
        let mag = s.mag_to_gauss();
        for (k, m) in mag.iter().enumerate() {
            assert!((m - g.mag_gauss[k]).abs() <= 0.5e-4 + 1e-12);
            assert!((s.accel_to_g()[k] - g.accel_g[k]).abs() < 1e-6);
            assert!((s.gyro_to_rad_per_s()[k] - g.gyro_rad_s[k]).abs() < 1e-6);
        }
    }

    #[test]
    fn drop_late_sets_overrun() {
        let mut d = Adis16480::new(model(AdisOptions {
            drop_late: true,
            ..AdisOptions::default()
        }));
        d.read_sample().unwrap();
        d.bus_mut().now = 0.0505;
        let s = d.read_sample().unwrap();
        assert_eq!(s.seq_cnt, 5);
        assert_ne!(s.sys_e_flag & adis16480::FLAG_OVERRUN, 0);
    }

    #[test]
    fn correction_registers_apply_the_device_equation() {
        let mut d = Adis16480::new(model(AdisOptions::default()));
        let codes = RegisterCodes {
            hard_iron: [1000, 0, 0],
            soft_iron: [[0x4000, 0, 0], [0, 0, 0], [0, 0, 0]],
        };
        d.write_correction(&codes).unwrap();
        assert_eq!(d.bus_mut().m.codes(), codes);
        let s: SampleWords = d.read_sample().unwrap();
        let raw = d.bus_mut().m.scenario().sample(0).mag_gauss;
        let x = s.mag_to_gauss()[0];
        assert!(
            (x - (1.5 * raw[0] + 0.1)).abs() <= 0.5e-4 + 1e-12,
            "{x} {raw:?}"
        );
    }

    #[test]
    fn flash_update_counts_and_can_fail() {
        let mut d = Adis16480::new(model(AdisOptions::default()));
        let codes = RegisterCodes {
            hard_iron: [5, 6, 7],
            ..RegisterCodes::default()
        };
        d.write_correction(&codes).unwrap();
        let (a, b) = d.flash_update(std::time::Duration::ZERO).unwrap();
        assert_eq!((a, b), (INITIAL_FLASH_COUNT, INITIAL_FLASH_COUNT + 1));
        assert_eq!(d.bus_mut().m.flash_codes(), codes);
        let mut d = Adis16480::new(model(AdisOptions {
            flash_fails: true,
            ..AdisOptions::default()
        }));
        let err = d.flash_update(std::time::Duration::ZERO).unwrap_err();
        assert!(err.is_verification_failure(), "{err}");
    }

    #[test]
    fn disconnect_after_n_samples() {
        let mut d = Adis16480::new(model(AdisOptions {
            disconnect_after: Some(2),
            ..AdisOptions::default()
        }))
        .with_retries(0);
        for k in 0..2 {
            d.bus_mut().now = k as f64 * 0.011;
            assert!(d.read_sample().unwrap().is_fresh());
        }
        d.bus_mut().now = 1.0;
        assert!(d.read_sample().is_err());
    }
}
