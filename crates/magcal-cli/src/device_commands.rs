//! The device subcommands: `capture`, `write`, `read-registers` and
//! `emulate`, called by `main.rs`. The work is done by the library
//! modules ([`crate::device`], [`crate::capture`], [`crate::emulator`]);
//! these functions open ports and files, print, and turn failures into
//! errors with the right exit code.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{Context as _, Result, anyhow, bail};
use serde_json::{Map, Value};

use crate::capture::{self, AdisSource, CaptureError, Limits, LinesSource, Progress, Summary};
use crate::cli::MethodArg;
use crate::cli::{
    CaptureArgs, EmulateArgs, GyroUnitArg, PortArgs, ProtocolArg, ReadRegistersArgs, WriteArgs,
};
use crate::commands::DeviceFailure;
use crate::device::adis16480::{
    self, Adis16480, DeviceError, FLASH_UPDATE_WAIT, describe_frame, regs,
};
use crate::device::bus::{FrameBus, RecordingBus};
use crate::device::buspirate::{self, BusPirate, BusPirateConfig};
use crate::device::correction::RegisterCodes;
use crate::emulator::{self, EmulatorOptions, Faults, Protocol, Scenario};
use crate::guide_tui::LiveDisplay;
use crate::guide_view::{Plan, Snapshot, View};
use crate::json::CalibrationDoc;
use crate::logfile::{Header, LogWriter};
use crate::verdict::verdict;

/// A flag set by the first SIGINT, SIGTERM or SIGHUP; a second one ends
/// the process at once (exit code 130).
///
/// # Errors
/// The handlers cannot be installed.
pub fn stop_flag() -> Result<Arc<AtomicBool>> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM, SIGHUP] {
        signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag))
            .context("cannot install the signal handlers")?;
        signal_hook::flag::register(sig, Arc::clone(&flag))
            .context("cannot install the signal handlers")?;
    }
    Ok(flag)
}

fn require_port(p: &PortArgs) -> Result<&str> {
    p.port
        .as_deref()
        .ok_or_else(|| anyhow!("--port PORT is required (the Bus Pirate's serial port)"))
}

fn bp_config(p: &PortArgs) -> BusPirateConfig {
    BusPirateConfig {
        timeout: Duration::from_millis(p.timeout_ms),
        frames_per_write: usize::from(p.frames_per_write),
        power: p.power,
        ..BusPirateConfig::default()
    }
}

fn device_err<E: std::error::Error + 'static>(e: DeviceError<E>) -> anyhow::Error {
    anyhow::Error::new(DeviceFailure::from_device(e))
}

/// Opens the Bus Pirate on `port` and identifies the ADIS16480 behind it.
fn connect(
    p: &PortArgs,
) -> Result<(
    Adis16480<BusPirate<serialport::TTYPort>>,
    adis16480::Identity,
)> {
    let port = require_port(p)?;
    let bp = BusPirate::open(port, bp_config(p)).map_err(|e| {
        anyhow::Error::new(DeviceFailure {
            message: e.to_string(),
            verification: false,
        })
    })?;
    let mut dev = Adis16480::new(bp);
    let id = dev
        .identify()
        .map_err(device_err)
        .with_context(|| format!("identifying the device on {port}"))?;
    Ok((dev, id))
}

fn unix_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

fn metadata(args: &CaptureArgs, port: &str, device: String) -> Result<Map<String, Value>> {
    let mut m = Map::new();
    m.insert("magcal_version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert(
        "command".into(),
        std::env::args().collect::<Vec<_>>().join(" ").into(),
    );
    m.insert("port".into(), port.into());
    let protocol = match args.protocol {
        ProtocolArg::Adis16480 => "adis16480",
        ProtocolArg::Lines => "lines",
    };
    m.insert("protocol".into(), protocol.into());
    m.insert("device".into(), device.into());
    if args.protocol == ProtocolArg::Lines {
        let unit = match args.gyro_unit {
            GyroUnitArg::RadPerS => "rad/s",
            GyroUnitArg::DegPerS => "deg/s",
        };
        m.insert("gyro_unit".into(), unit.into());
        m.insert("baud".into(), args.baud.into());
    }
    for kv in &args.meta {
        let Some((k, v)) = kv.split_once('=') else {
            bail!("--meta takes KEY=VALUE, got '{kv}'");
        };
        let k = k.trim();
        if k.is_empty() || m.contains_key(k) || k == crate::logfile::META_CORRECTION_REGISTERS {
            bail!("--meta: '{k}' is empty or a key magcal writes itself");
        }
        m.insert(k.to_string(), v.into());
    }
    Ok(m)
}

fn create_out(path: &Path, force: bool) -> Result<File> {
    let mut o = OpenOptions::new();
    o.write(true);
    if force {
        o.create(true).truncate(true);
    } else {
        o.create_new(true);
    }
    o.open(path).with_context(|| {
        if path.exists() && !force {
            format!(
                "{} exists: choose another --out or add --force",
                path.display()
            )
        } else {
            format!("cannot create {}", path.display())
        }
    })
}

/// The guide's view of a progress snapshot.
fn progress_view(p: &Progress<'_>, method: magcal_core::Method) -> View {
    View::new(&Snapshot {
        plan: Plan::new(method, p.stats.last_accel().is_some()),
        tracker: p.tracker,
        coverage: p.coverage_state,
        stats: p.stats,
        records: p.records,
        elapsed_s: p.elapsed_s,
        rate_hz: p.rate_hz,
        resyncs: p.resyncs,
    })
}

/// The guide's view at the end of a capture.
fn summary_view(s: &Summary, method: magcal_core::Method) -> View {
    View::new(&Snapshot {
        plan: Plan::new(method, s.stats.last_accel().is_some()),
        tracker: &s.tracker,
        coverage: &s.coverage_state,
        stats: &s.stats,
        records: s.records,
        elapsed_s: s.elapsed_s,
        rate_hz: s.rate_hz,
        resyncs: s.resyncs,
    })
}

fn finish_capture<W: crate::logfile::Durable>(
    result: std::result::Result<Summary, CaptureError>,
    log: LogWriter<W>,
    out: &Path,
    display: &mut LiveDisplay,
    method: MethodArg,
) -> Result<()> {
    let finished = log.finish();
    let summary = match &result {
        Ok(s) => Some(s),
        Err(CaptureError::Source { summary, .. }) => Some(summary.as_ref()),
        Err(CaptureError::Write { .. }) => None,
    };
    if let Some(s) = summary {
        display.finish(&summary_view(s, method.method()));
    }
    match result {
        Ok(summary) => {
            finished.with_context(|| format!("writing {}", out.display()))?;
            println!("{}: {}", out.display(), summary.line());
            println!("{}", verdict(out, &method.to_string()).line(out));
            Ok(())
        }
        Err(e) => {
            if let CaptureError::Source { summary, .. } = &e {
                println!("{}: {}", out.display(), summary.line());
                if summary.records > 0 {
                    println!("{}", verdict(out, &method.to_string()).line(out));
                }
            }
            let verification = false;
            Err(anyhow::Error::new(DeviceFailure {
                message: e.to_string(),
                verification,
            }))
            .with_context(|| format!("capture into {} stopped", out.display()))
        }
    }
}

/// `magcal capture`.
///
/// # Errors
/// No port, an unreachable or wrong device (exit 1 for a wrong PROD_ID),
/// an existing `--out`, a disconnect or full disk during the capture
/// (the records before are kept).
pub fn capture(args: &CaptureArgs) -> Result<()> {
    let port = require_port(&args.port)?.to_string();
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be > 0 seconds, got {d}"
        );
    }
    if let Some(r) = args.rate {
        anyhow::ensure!(r.is_finite() && r > 0.0, "--rate must be > 0 Hz, got {r}");
    }
    let limits = Limits {
        duration: args.duration.map(Duration::from_secs_f64),
        samples: args.samples,
        rate_hz: args.rate,
    };
    let stop = stop_flag()?;
    let mut display = LiveDisplay::new(args.quiet);
    let method = args.method;
    match args.protocol {
        ProtocolArg::Adis16480 => {
            let (mut dev, id) = connect(&args.port)?;
            if let Some(r) = args.rate {
                dev.set_dec_rate(capture::dec_rate_for(r))
                    .map_err(device_err)?;
            }
            let dec = dev.dec_rate().map_err(device_err)?;
            // The device applies these to its output: recorded, so that
            // `calibrate` can undo them and correct the raw sensor.
            let applied = dev.read_correction().map_err(device_err)?;
            dev.select_page0().map_err(device_err)?;
            let mut header = capture::adis_header(&id, dec, args.rate, unix_ns());
            let desc = header.device_description();
            header.metadata = metadata(args, &port, desc.clone())?;
            header.set_correction_registers(&applied);
            let file = create_out(&args.out, args.force)?;
            let mut log = LogWriter::create(file, &header)
                .with_context(|| format!("writing {}", args.out.display()))?;
            display.note(&format!(
                "capturing {desc} on {port} into {} (Ctrl-C stops)",
                args.out.display()
            ));
            if applied != RegisterCodes::IDENTITY {
                display.note(
                    "the device applies a correction (its correction registers are not zero): \
                     recorded in the log's header; `magcal calibrate` undoes it and computes the \
                     correction of the raw sensor",
                );
            }
            let mut source = AdisSource::new(dev);
            let result = capture::run(&mut source, &mut log, &header, limits, &stop, &mut |p| {
                display.update(&progress_view(p, method.method()))
            });
            let disconnected = matches!(
                &result,
                Err(CaptureError::Source {
                    error: capture::SourceError::Disconnected(_),
                    ..
                })
            );
            let finished = finish_capture(result, log, &args.out, &mut display, method);
            if !disconnected {
                source.dev.into_bus().close();
            }
            finished
        }
        ProtocolArg::Lines => {
            let serial = buspirate::open_serial(&port, args.baud)
                .with_context(|| format!("cannot open {port}"))?;
            let units_per_dps = match args.gyro_unit {
                GyroUnitArg::RadPerS => std::f64::consts::PI / 180.0,
                GyroUnitArg::DegPerS => 1.0,
            };
            let mut header = Header::lines(units_per_dps);
            header.start_unix_ns = unix_ns();
            header.rate_hz = args.rate.unwrap_or(0.0);
            header.metadata = metadata(args, &port, "text-line device".into())?;
            let file = create_out(&args.out, args.force)?;
            let mut log = LogWriter::create(file, &header)
                .with_context(|| format!("writing {}", args.out.display()))?;
            display.note(&format!(
                "capturing text lines on {port} into {} (Ctrl-C stops)",
                args.out.display()
            ));
            let mut source = LinesSource::new(serial);
            let result = capture::run(&mut source, &mut log, &header, limits, &stop, &mut |p| {
                display.update(&progress_view(p, method.method()))
            });
            if source.skipped > 0 {
                display.note(&format!(
                    "{} lines did not parse and were skipped",
                    source.skipped
                ));
            }
            finish_capture(result, log, &args.out, &mut display, method)
        }
    }
}

/// The register codes of a calibration document, and whether the document
/// says which correction the device applied while its data were recorded
/// (`capture_correction.recorded`).
fn read_codes(path: &Path) -> Result<(RegisterCodes, bool)> {
    let text =
        fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let doc =
        CalibrationDoc::from_json(&text).with_context(|| format!("reading {}", path.display()))?;
    let adis = doc.adis16480.ok_or_else(|| {
        anyhow!(
            "{} has no \"adis16480\" section: make it with `magcal calibrate LOG --registers --json {}`",
            path.display(),
            path.display()
        )
    })?;
    let known = doc.capture_correction.as_ref().is_some_and(|c| c.recorded);
    Ok((adis.codes(), known))
}

/// The frames of `write_correction` (and `flash_update` with
/// `persist`) as the driver sends them, against an emulated part.
fn dry_run_frames(codes: &RegisterCodes, persist: bool) -> Result<Vec<(u16, u16)>> {
    let scenario = Scenario::new(1, 100.0, Some(12), None)?;
    let model = emulator::adis::AdisModel::new(scenario, Default::default(), 0);
    let bus = RecordingBus::new(emulator::adis::ModelBus { m: model, now: 0.0 });
    let mut dev = Adis16480::new(bus);
    dev.write_correction(codes).map_err(device_err)?;
    if persist {
        dev.flash_update(Duration::ZERO).map_err(device_err)?;
    }
    Ok(dev.into_bus().log)
}

/// Prints frames with what each does, tracking the selected page.
fn print_frames(frames: &[(u16, u16)]) {
    let mut page: Option<u8> = None;
    for (f, _) in frames {
        println!("0x{f:04X}  {}", describe_frame(*f, page));
        if f & 0xFF00 == 0x8000 {
            page = Some((f & 0xFF) as u8);
        }
    }
}

/// `magcal write`.
///
/// # Errors
/// No `adis16480` section, an unreachable or wrong device, a register that
/// does not read back, a failed flash update (exit 1 for the device
/// checks).
pub fn write(args: &WriteArgs) -> Result<()> {
    let (codes, capture_known) = read_codes(&args.from)?;
    if args.dry_run {
        let frames = dry_run_frames(&codes, args.persist)?;
        println!(
            "# dry run: the SPI frames `magcal write{}` sends after identifying the device",
            if args.persist { " --persist" } else { "" }
        );
        println!("# (one frame per chip-select cycle; reads are answered in the next frame)");
        print_frames(&frames);
        if args.persist {
            println!(
                "# between the flash update and the next read, magcal waits {} ms",
                FLASH_UPDATE_WAIT.as_millis()
            );
        }
        return Ok(());
    }
    let (mut dev, id) = connect(&args.port)?;
    let current = dev.read_correction().map_err(device_err)?;
    if current != RegisterCodes::IDENTITY && !capture_known {
        eprintln!(
            "magcal: warning: the device holds a correction (its registers are not zero) and {} \
             does not say which correction its data were recorded with (a CSV or a log.bin 1.0): \
             if they were recorded with this correction applied, the new values correct an \
             already-corrected output. Capture a new log with this magcal and calibrate that.",
            args.from.display()
        );
    }
    if current == codes {
        println!(
            "{}: the 12 correction registers already hold these values: nothing written{}",
            id.product.name(),
            if args.persist {
                ", flash not updated (no wear for unchanged values)"
            } else {
                ""
            }
        );
        dev.select_page0().map_err(device_err)?;
        dev.into_bus().close();
        return Ok(());
    }
    let written = dev.write_correction(&codes).map_err(device_err);
    if let Err(e) = written {
        dev.into_bus().close();
        return Err(e.context("writing the correction registers"));
    }
    println!(
        "{} serial 0x{:04X}: wrote the 12 correction registers and read them back: all match",
        id.product.name(),
        id.serial
    );
    if args.persist {
        match dev.flash_update(FLASH_UPDATE_WAIT) {
            Ok((before, after)) => {
                println!("saved to flash: FLSHCNT {before} -> {after}, SYS_E_FLAG bit 6 clear");
            }
            Err(e) => {
                dev.into_bus().close();
                return Err(device_err(e).context("saving to flash"));
            }
        }
    } else {
        println!(
            "not saved to flash: the values last until power-off (add --persist to save them)"
        );
    }
    dev.into_bus().close();
    Ok(())
}

/// `magcal read-registers`.
///
/// # Errors
/// An unreachable or wrong device.
pub fn read_registers(args: &ReadRegistersArgs) -> Result<()> {
    let (mut dev, id) = connect(&args.port)?;
    let text = registers_report(&mut dev, &id).map_err(device_err)?;
    dev.into_bus().close();
    print!("{text}");
    Ok(())
}

/// The text of `magcal read-registers`.
///
/// # Errors
/// A bus error.
pub fn registers_report<B: FrameBus>(
    dev: &mut Adis16480<B>,
    id: &adis16480::Identity,
) -> std::result::Result<String, DeviceError<B::Error>> {
    use std::fmt::Write as _;
    let dec = dev.dec_rate()?;
    let flags = dev.read_regs(&[regs::SYS_E_FLAG, regs::DIAG_STS])?;
    let count = dev.flash_count()?;
    let codes = dev.read_correction()?;
    dev.select_page0()?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "device: {} (PROD_ID 0x{:04X}), firmware {}, serial 0x{:04X}",
        id.product.name(),
        id.prod_id,
        id.firmware(),
        id.serial
    );
    let _ = writeln!(
        s,
        "DEC_RATE: {dec} (output rate {:.1} Hz)",
        adis16480::BASE_RATE_HZ / (f64::from(dec) + 1.0)
    );
    let _ = writeln!(
        s,
        "SYS_E_FLAG: 0x{:04X}   DIAG_STS: 0x{:04X}",
        flags[0], flags[1]
    );
    let _ = writeln!(s, "FLSHCNT: {count}");
    let _ = writeln!(s, "correction registers (page 2):");
    let h = codes.hard_iron_gauss();
    let sm = codes.soft_iron_matrix();
    for (k, ((r, w), (_, code))) in regs::CORRECTION
        .iter()
        .zip(codes.words())
        .zip(codes.named())
        .enumerate()
    {
        let value = if k < 3 {
            format!("{:+.4} G", h[k])
        } else {
            let (i, j) = ((k - 3) / 3, (k - 3) % 3);
            format!("{:+.6}", sm[(i, j)])
        };
        let _ = writeln!(
            s,
            "  {:<14} 0x{:02X}  0x{w:04X}  {code:>6}  {value}",
            r.name, r.addr
        );
    }
    let _ = writeln!(
        s,
        "as the device applies them (assumed, docs/device.md): m_out = (I + S) m_raw + H"
    );
    let g = codes.gain_matrix();
    for i in 0..3 {
        let _ = writeln!(
            s,
            "  [{:>10.6} {:>10.6} {:>10.6}]   H {:+.4} G",
            g[(i, 0)],
            g[(i, 1)],
            g[(i, 2)],
            h[i]
        );
    }
    Ok(s)
}

/// `magcal emulate`.
///
/// # Errors
/// Bad options (exit 2), no pty, the link path taken.
pub fn emulate(args: &EmulateArgs) -> Result<()> {
    let mut faults = Faults::default();
    for f in &args.faults {
        faults.add(f).map_err(|e| anyhow!("--fault {f}: {e}"))?;
    }
    anyhow::ensure!(
        args.rate.is_finite() && args.rate > 0.0,
        "--rate must be > 0 Hz, got {}",
        args.rate
    );
    if let Some(n) = args.noise {
        anyhow::ensure!(
            n.is_finite() && n >= 0.0,
            "--noise must be >= 0 gauss, got {n}"
        );
    }
    let opts = EmulatorOptions {
        link: args.link.clone(),
        seed: args.seed,
        rate_hz: args.rate,
        samples_per_turn: args.samples_per_turn,
        noise: args.noise,
        faults,
        drop_late: args.drop_late,
        protocol: match args.protocol {
            ProtocolArg::Adis16480 => Protocol::Adis16480,
            ProtocolArg::Lines => Protocol::Lines,
        },
    };
    if let Some(t) = &args.truth {
        let scenario = Scenario::new(args.seed, args.rate, args.samples_per_turn, args.noise)
            .context("cannot build the scenario")?;
        fs::write(t, scenario.truth_doc().to_json_pretty())
            .with_context(|| format!("cannot write {}", t.display()))?;
    }
    let stop = stop_flag()?;
    let quiet = args.quiet;
    let summary = emulator::run(&opts, &stop, |link, name| {
        println!("{} -> {name}", link.display());
        let _ = io::stdout().flush();
        if !quiet {
            let what = match opts.protocol {
                Protocol::Adis16480 => "a Bus Pirate with an ADIS16480",
                Protocol::Lines => "a text-line magnetometer",
            };
            eprintln!(
                "magcal emulate: {what} on {name}, linked at {} (seed {}, {} Hz); Ctrl-C stops",
                link.display(),
                opts.seed,
                opts.rate_hz
            );
        }
    })?;
    if !quiet {
        eprintln!(
            "magcal emulate: {} samples served, {} garbled and {} shortened reply chunks, FLSHCNT {}{}",
            summary.samples,
            summary.garbled,
            summary.dropped,
            summary.flash_count,
            if summary.disconnected {
                "; disconnected as asked"
            } else {
                ""
            }
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::adis16480::page_frame;

    #[test]
    fn dry_run_lists_the_write_and_flash_frames() {
        let codes = RegisterCodes {
            hard_iron: [0x1234, 0, 0],
            ..RegisterCodes::default()
        };
        let frames = dry_run_frames(&codes, true).unwrap();
        let sent: Vec<u16> = frames.iter().map(|f| f.0).collect();
        assert_eq!(&sent[..3], &[page_frame(2), 0xA834, 0xA912]);
        assert!(sent.contains(&0x8208), "{sent:04X?}");
        let text: Vec<String> = {
            let mut page = None;
            sent.iter()
                .map(|f| {
                    let d = describe_frame(*f, page);
                    if f & 0xFF00 == 0x8000 {
                        page = Some((f & 0xFF) as u8);
                    }
                    d
                })
                .collect()
        };
        assert!(
            text.iter()
                .any(|t| t == "write GLOB_CMD low byte 0x08 (flash update)")
        );
        assert!(text.iter().any(|t| t == "read SOFT_IRON_S33"));
    }
}
