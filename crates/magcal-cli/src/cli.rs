//! The command line, as clap derive types: the doc comments are the help
//! text (see `docs/cli.md` for the full reference).

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use magcal_core::methods::functional::FunctionalForm;

use crate::device::correction::Normalization;

/// magcal: three-axis magnetometer calibration (the three-step method of
/// Gainutdinova & Emaletdinova, and beyond).
///
/// Exit codes: 0 success, 1 the data cannot be calibrated (the message says
/// why and what to record instead) or the device failed a verification
/// (wrong PROD_ID, a register that does not read back, a failed flash
/// update), 2 usage or I/O error.
#[derive(Debug, Parser)]
#[command(name = "magcal", version, propagate_version = true)]
pub struct Cli {
    /// The command to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
// Parsed once per run: the size of `calibrate`'s options does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Calibrate a magnetometer log (log.bin or CSV) and print a report.
    ///
    /// A log.bin (from `magcal capture`) is recognised by its first bytes;
    /// its turns are labelled from the accelerometer and gyro.
    ///
    /// The CSV needs a header row naming its columns: mx,my,mz are required;
    /// t, ax,ay,az, gx,gy,gz and turn (x, y, z or empty) are optional; other
    /// columns are ignored; lines starting with '#' are comments. Any
    /// consistent unit works.
    Calibrate(CalibrateArgs),
    /// Simulate the paper's three-turn protocol and write it as CSV.
    ///
    /// An ADIS16480-like sensor (scales about 1 %, misalignment 1.5-2.5
    /// degrees, non-orthogonality about 1 %, offset about 0.1 G) in a 0.5 G
    /// field with 71 degrees of dip, turned once about each body axis held
    /// vertical (z, then y, then x) at 100 Hz. The same seed always gives
    /// the same file.
    Simulate(SimulateArgs),
    /// Compare two calibrations of one sensor (cal.json files from
    /// `calibrate --json`): did its calibration change?
    ///
    /// Raw samples are generated from the first calibration's model of the
    /// sensor (its inverse correction of a field at its strength and
    /// inclination) and corrected by both: the heading difference over a
    /// level turn and the 3-D angle over all attitudes (max and rms), and
    /// whether the rms heading difference exceeds the two predicted
    /// heading errors combined (or which calibration has none).
    Compare(CompareArgs),
    /// Record an ADIS16480 (through a Bus Pirate) or a text-line device
    /// into a crash-safe log.bin.
    ///
    /// Records until --duration or --samples is reached or Ctrl-C, showing
    /// on stderr (when it is a terminal) the samples, the rate, which body
    /// axis is vertical, how far the current turn has gone, which turns
    /// are complete and the sphere coverage. The file is valid whatever
    /// stops the capture (see docs/log-format.md).
    Capture(CaptureArgs),
    /// Write a calibration (cal.json from `calibrate --registers --json`)
    /// to the ADIS16480's 12 correction registers, verify them, and with
    /// --persist save them to its flash.
    Write(WriteArgs),
    /// Show the ADIS16480's identity and correction registers.
    ReadRegisters(ReadRegistersArgs),
    /// Play a Bus Pirate with an ADIS16480 behind it on a pseudo-terminal
    /// (for tests and demos without hardware).
    ///
    /// Links PATH to the device side of a new pty pair and serves it until
    /// Ctrl-C: the paper's three-turn motion from the core's simulator,
    /// with a known distortion (written by --truth), the hard- and
    /// soft-iron registers applied by the assumed device equation, and
    /// the flash counter.
    Emulate(EmulateArgs),
    /// Export a calibration (cal.json) in another tool's own convention:
    /// ArduPilot .param, PX4 .params, MATLAB, a C header or JSON.
    ///
    /// A target that cannot carry part of the correction says so in a
    /// comment, with its heading cost; a mirrored correction (det T < 0)
    /// is refused by ardupilot and px4 (exit 1). See docs/cli.md.
    Export(crate::export_cli::ExportArgs),
    /// Apply a calibration (cal.json) to a log (CSV or log.bin) and write
    /// CSV: the corrected field, the tilt-compensated heading where an
    /// accelerometer is present, the true heading with --declination.
    Apply(crate::export_cli::ApplyArgs),
}

/// A calibration method of the core, by name (`Method::parse`): every
/// method `magcal-core` knows is accepted, so new ones work here as soon as
/// the core has them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MethodArg(pub magcal_core::Method);

impl MethodArg {
    /// The paper's three steps (the default).
    pub const PAPER: MethodArg = MethodArg(magcal_core::Method::Paper);

    /// The core's method.
    pub fn method(self) -> magcal_core::Method {
        self.0
    }
}

impl std::fmt::Display for MethodArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.0.as_str())
    }
}

fn parse_method(s: &str) -> Result<MethodArg, String> {
    magcal_core::Method::parse(s)
        .map(MethodArg)
        .map_err(|e| e.to_string())
}

/// The functional J minimised in steps 2 and 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FunctionalArg {
    /// The paper's eq. 11: the squared range (max - min) of the held
    /// component over each turn.
    Range,
    /// The variance of the held component over each turn: smooth and
    /// steadier under noise.
    Variance,
}

impl FunctionalArg {
    /// The core's functional form.
    pub fn form(self) -> FunctionalForm {
        match self {
            FunctionalArg::Range => FunctionalForm::Range,
            FunctionalArg::Variance => FunctionalForm::Variance,
        }
    }
}

/// Arguments of `magcal calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// The log to calibrate: a log.bin from `magcal capture`, an ArduPilot
    /// DataFlash .bin (the onboard compass correction undone) or a CSV with
    /// a header row; the format is detected from the content, not the
    /// name; '-' reads standard input. Several files are a batch,
    /// calibrated in parallel on every core.
    #[arg(value_name = "FILE", required = true, num_args = 1..)]
    pub files: Vec<PathBuf>,

    /// Calibration method: auto (default: the best the data support),
    /// paper, full, mle, accel, sphere, diag or sym (docs/methods.md).
    #[arg(long, value_parser = parse_method, default_value = "auto")]
    pub method: MethodArg,

    /// Functional minimised in steps 2 and 3 of the paper's method.
    #[arg(long, value_enum, default_value_t = FunctionalArg::Range)]
    pub functional: FunctionalArg,

    /// Turn the outlier screening off: every sample is fitted, none is
    /// rejected (the JSON's "screening" says "enabled": false).
    #[arg(long)]
    pub no_robust: bool,

    /// Also write the calibration as JSON (schema magcal.calibration/1) to
    /// PATH; '-' writes it to stdout and the report to stderr.
    #[arg(long, value_name = "PATH|-")]
    pub json: Option<PathBuf>,

    /// Compare with a known truth (a JSON written by `magcal simulate
    /// --truth`): reports the calibration-induced heading error.
    #[arg(long, value_name = "truth.json")]
    pub truth: Option<PathBuf>,

    /// Draw the paper's figure as SVG: the x–y, x–z and y–z projections of
    /// the raw data and after each step, and the sphere coverage.
    #[arg(long, value_name = "out.svg")]
    pub plot: Option<PathBuf>,

    /// Also give the ADIS16480 register form of the correction (the
    /// paper's eq. 13 and the 12 register codes, by the assumed device
    /// equation of docs/device.md); with --json, under "adis16480". The
    /// offset must be in gauss (a log.bin of an ADIS16480 is). A value
    /// that does not fit its register is an error (exit 1).
    #[arg(long)]
    pub registers: bool,

    /// How the correction is scaled for the registers: s33 (1 + s33 = 1.0,
    /// as the paper's eq. 13), det (as calibrated), or a field strength in
    /// gauss (the output then reads that strength).
    #[arg(long, value_name = "s33|det|GAUSS", default_value = "s33", value_parser = parse_normalization, requires = "registers")]
    pub normalize: Normalization,

    /// A flight log's compass instance (0-based, as COMPASS_PRIMARY): the
    /// default is COMPASS_PRIMARY, else the first compass with
    /// COMPASS_USEn = 1 and data.
    #[arg(long, value_name = "N")]
    pub compass: Option<usize>,

    /// The sensor to calibrate: mag (the magnetometer, default) or accel
    /// (the accelerometer, from static poses: hold the device still in
    /// six or more orientations; see docs/cli.md). With accel the JSON is
    /// a magcal.accel_calibration/1 document.
    #[arg(long, value_enum, default_value_t = SensorArg::Mag)]
    pub sensor: SensorArg,

    /// --sensor accel: the model, auto (the richest the poses support),
    /// diagonal (offset and scale, >= 6 orientations), symmetric (and
    /// cross-axis terms, >= 9 well-spread orientations) or six-face (the
    /// six faces assumed axis-aligned: also the rotation).
    #[arg(long, value_name = "MODEL", default_value = "auto")]
    pub accel_model: String,

    /// --sensor accel: gravity in the accelerometer's unit (default:
    /// 9.80665 when the readings are about that, else 1).
    #[arg(long, value_name = "G")]
    pub gravity: Option<f64>,

    /// --sensor accel: the accelerometer's noise (σ of one sample, one
    /// axis; default: estimated from the steadiest windows).
    #[arg(long, value_name = "SIGMA")]
    pub accel_noise: Option<f64>,

    /// --sensor accel: samples per steadiness window (a pose holds at
    /// least two windows).
    #[arg(long, value_name = "N", default_value_t = 25)]
    pub pose_window: usize,

    /// Correct the accelerometer readings with this accelerometer
    /// calibration (from `calibrate --sensor accel --json`) before the
    /// magnetometer calibration uses them (the accelerometer-aided
    /// alignment, the turn labels).
    #[arg(long, value_name = "accel.json")]
    pub accel_cal: Option<PathBuf>,

    /// Write the fleet table: one CSV row per input file (source, status,
    /// sensor, method, offset, matrix, predicted heading error,
    /// inclination, field strength, coverage, warnings, input hash; the
    /// columns are listed in docs/cli.md). Files that failed get a row
    /// with their error. A progress bar shows on stderr (when it is a
    /// terminal) for batches.
    #[arg(long, value_name = "summary.csv")]
    pub summary: Option<PathBuf>,
    /// Handedness, hemisphere, the accelerometer's sign, the location and
    /// date for the Earth field model.
    #[command(flatten)]
    pub conventions: crate::conventions_cli::ConventionArgs,
    /// The tilt, degrees, allowed for each turn's axis from the vertical
    /// in the predicted heading error of the turn-only methods (paper,
    /// full, mle) when no accelerometer measures it: 1 (hand-held turns
    /// on a table) unless given; a turntable user passes e.g. 0.05
    /// (docs/methods.md, "Predicted heading error").
    #[arg(long, value_name = "DEG", default_value_t = magcal_core::methods::heading_error::DEFAULT_TURN_TILT_DEG)]
    pub turn_tilt: f64,
    /// Refine an earlier calibration: the fit becomes a MAP estimate with
    /// this calibration (a magcal.calibration/1 JSON) as the prior, with
    /// its uncertainty.covariance (or a stated default, docs/methods.md);
    /// `log` uses a flight log's stored calibration. Off by default.
    #[arg(long, value_name = "cal.json|log")]
    pub prior: Option<PathBuf>,

    /// No prior (overrides --prior).
    #[arg(long)]
    pub no_prior: bool,
    /// The unit of a CSV's gyro columns gx, gy, gz: rad/s or deg/s. Without
    /// it the unit is measured from the data (the rotation the
    /// magnetometer sees, which needs the time column t), or undetermined
    /// and the gyro's rate not used. A unit the data contradict is refused
    /// (exit 1). A log.bin and flight logs hold rad/s.
    #[arg(long, value_enum, value_name = "UNIT")]
    pub gyro_unit: Option<GyroUnitArg>,
}

impl GyroUnitArg {
    /// The core's unit.
    pub fn unit(self) -> magcal_core::methods::gyro::GyroUnit {
        match self {
            GyroUnitArg::RadPerS => magcal_core::methods::gyro::GyroUnit::RadPerS,
            GyroUnitArg::DegPerS => magcal_core::methods::gyro::GyroUnit::DegPerS,
        }
    }
}

/// Which sensor `magcal calibrate` calibrates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SensorArg {
    /// The magnetometer.
    Mag,
    /// The accelerometer, from static poses.
    Accel,
}

fn parse_normalization(s: &str) -> Result<Normalization, String> {
    Normalization::parse(s)
}

/// How to reach the Bus Pirate.
#[derive(Debug, Clone, Args)]
pub struct PortArgs {
    /// The Bus Pirate's serial port (e.g. /dev/ttyUSB0, or the --link
    /// path of `magcal emulate`).
    #[arg(long, value_name = "PORT")]
    pub port: Option<String>,

    /// Reply timeout, milliseconds (on top of the bytes' time on the
    /// line).
    #[arg(long, value_name = "MS", default_value_t = 200)]
    pub timeout_ms: u64,

    /// Frames written before their replies are read (1–64).
    #[arg(long, value_name = "N", default_value_t = 16, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub frames_per_write: u16,

    /// Switch on the Bus Pirate's power supplies (only for a board whose
    /// current they can carry).
    #[arg(long)]
    pub power: bool,
}

/// What `magcal capture` and `magcal emulate` talk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ProtocolArg {
    /// An ADIS16480 (or ADIS16488) behind a Bus Pirate in binary SPI mode.
    Adis16480,
    /// Any device printing one sample per text line: mx,my,mz, optionally
    /// followed by ax,ay,az and then gx,gy,gz.
    Lines,
}

/// The unit of the gyro values of a text-line device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GyroUnitArg {
    /// Radians per second.
    #[value(name = "rad/s")]
    RadPerS,
    /// Degrees per second.
    #[value(name = "deg/s")]
    DegPerS,
}

/// Arguments of `magcal capture`.
#[derive(Debug, Args)]
pub struct CaptureArgs {
    /// The port and the Bus Pirate's settings.
    #[command(flatten)]
    pub port: PortArgs,

    /// The log to write (refused if it exists, unless --force).
    #[arg(long, value_name = "log.bin")]
    pub out: PathBuf,

    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,

    /// Stop after this many samples.
    #[arg(long, value_name = "N")]
    pub samples: Option<u64>,

    /// Record at most this many samples per second; for the ADIS16480 it
    /// also sets DEC_RATE = round(2460 / HZ) - 1 (default: every new
    /// magnetometer sample, DEC_RATE unchanged).
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,

    /// What the device speaks.
    #[arg(long, value_enum, default_value_t = ProtocolArg::Adis16480)]
    pub protocol: ProtocolArg,

    /// Baud rate of a text-line device (the Bus Pirate always uses
    /// 115200).
    #[arg(long, value_name = "BAUD", default_value_t = 115_200)]
    pub baud: u32,

    /// Unit of a text-line device's gyro values.
    #[arg(long, value_enum, default_value_t = GyroUnitArg::RadPerS)]
    pub gyro_unit: GyroUnitArg,

    /// Free metadata for the log's header, KEY=VALUE (repeatable).
    #[arg(long = "meta", value_name = "KEY=VALUE")]
    pub meta: Vec<String>,

    /// Overwrite --out if it exists.
    #[arg(long)]
    pub force: bool,

    /// No progress display.
    #[arg(long, short)]
    pub quiet: bool,

    /// The method the recording is for: the live guide asks for what it
    /// needs (auto with an accelerometer runs accel: no vertical turns),
    /// and the closing verdict calibrates the log with it.
    #[arg(long, value_parser = parse_method, default_value = "auto")]
    pub method: MethodArg,
}

/// Arguments of `magcal write`.
#[derive(Debug, Args)]
pub struct WriteArgs {
    /// The port and the Bus Pirate's settings.
    #[command(flatten)]
    pub port: PortArgs,

    /// The calibration (magcal.calibration/1 with an "adis16480" section,
    /// from `magcal calibrate LOG --registers --json cal.json`).
    #[arg(long, value_name = "cal.json")]
    pub from: PathBuf,

    /// After the registers verify, save them to flash (GLOB_CMD bit 3),
    /// then check SYS_E_FLAG bit 6 and that FLSHCNT moved.
    #[arg(long)]
    pub persist: bool,

    /// Print the SPI frames that would be sent (against an emulated part),
    /// touching no port.
    #[arg(long)]
    pub dry_run: bool,
}

/// Arguments of `magcal read-registers`.
#[derive(Debug, Args)]
pub struct ReadRegistersArgs {
    /// The port and the Bus Pirate's settings.
    #[command(flatten)]
    pub port: PortArgs,
}

/// Arguments of `magcal emulate`.
#[derive(Debug, Args)]
pub struct EmulateArgs {
    /// Where to create the symlink to the emulator's serial port.
    #[arg(long, value_name = "PATH")]
    pub link: PathBuf,

    /// Write the raw sensor's truth (magcal.truth/1) here.
    #[arg(long, value_name = "truth.json")]
    pub truth: Option<PathBuf>,

    /// Seed of the simulated motion, noise and faults (2026, the seed of
    /// the shipped sample, by default).
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,

    /// Magnetometer rate of the emulated part, Hz (the motion's speed
    /// follows: 720 samples per turn by default).
    #[arg(long, value_name = "HZ", default_value_t = 100.0)]
    pub rate: f64,

    /// Samples in each of the three turns [default: 720].
    #[arg(long, value_name = "N")]
    pub samples_per_turn: Option<usize>,

    /// Magnetometer noise, gauss rms [default: 0.0005].
    #[arg(long, value_name = "SIGMA")]
    pub noise: Option<f64>,

    /// Inject a fault (repeatable): garbage=P, drop=P (probability per
    /// reply chunk), disconnect-after=N (samples), prod-id=0xXXXX,
    /// flash-fail.
    #[arg(long = "fault", value_name = "FAULT")]
    pub faults: Vec<String>,

    /// Drop samples the host is too late for and set the overrun flag, as
    /// the real part does (default: deliver every sample, late).
    #[arg(long)]
    pub drop_late: bool,

    /// What to play.
    #[arg(long, value_enum, default_value_t = ProtocolArg::Adis16480)]
    pub protocol: ProtocolArg,

    /// No messages on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Arguments of `magcal compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The first calibration (its model of the sensor makes the samples).
    pub first: PathBuf,
    /// The second calibration.
    pub second: PathBuf,
    /// Inclination of the field, degrees, when the first calibration has
    /// none of its own.
    #[arg(long, value_name = "DEG")]
    pub inclination: Option<f64>,
    /// Also write the comparison as JSON to PATH ('-': stdout, the report
    /// then goes to stderr).
    #[arg(long, value_name = "PATH|-")]
    pub json: Option<PathBuf>,
}

/// Arguments of `magcal simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Seed of the simulator's random streams.
    #[arg(long)]
    pub seed: u64,

    /// Where to write the CSV (`-` for stdout), or a log.bin (ADIS16480
    /// layout, as `magcal capture` writes) when the name ends in `.bin`.
    #[arg(long, value_name = "FILE.csv")]
    pub out: PathBuf,

    /// Also write the ground truth as JSON (schema magcal.truth/1).
    #[arg(long, value_name = "truth.json")]
    pub truth: Option<PathBuf>,

    /// Standard deviation of the magnetometer noise, gauss [default: 0.0005].
    #[arg(long, value_name = "SIGMA", allow_negative_numbers = true)]
    pub noise: Option<f64>,

    /// Quantisation step (LSB) of the magnetometer, gauss; 0 for none
    /// [default: 0.0001].
    #[arg(long, value_name = "LSB", allow_negative_numbers = true)]
    pub lsb: Option<f64>,

    /// Samples in each of the three turns [default: 720].
    #[arg(long, value_name = "N")]
    pub samples_per_turn: Option<usize>,

    /// Sample rate, Hz (default 100). With --samples-per-turn it sets how
    /// long each turn takes (and so the gyro rate): an hour of 2460 Hz is
    /// `--rate 2460 --samples-per-turn 2952000`.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn verify_cli() {
        Cli::command().debug_assert();
    }

    #[test]
    fn defaults() {
        let cli = Cli::try_parse_from(["magcal", "calibrate", "a.csv"]).unwrap();
        let Command::Calibrate(a) = cli.command else {
            panic!("not calibrate")
        };
        assert_eq!(a.method.method(), magcal_core::Method::Auto);
        assert!(!a.registers);
        assert_eq!(a.normalize, Normalization::S33);
        assert_eq!(a.functional, FunctionalArg::Range);
        assert!(a.json.is_none() && a.truth.is_none());
    }

    #[test]
    fn unknown_method_is_a_usage_error() {
        let err =
            Cli::try_parse_from(["magcal", "calibrate", "a.csv", "--method", "x"]).unwrap_err();
        assert_eq!(err.exit_code(), 2);
        assert!(err.to_string().contains("paper"), "{err}");
    }

    #[test]
    fn device_commands_parse() {
        let cli = Cli::try_parse_from([
            "magcal",
            "capture",
            "--port",
            "/dev/x",
            "--out",
            "l.bin",
            "--duration",
            "3",
        ])
        .unwrap();
        let Command::Capture(a) = cli.command else {
            panic!("not capture")
        };
        assert_eq!(a.port.port.as_deref(), Some("/dev/x"));
        assert_eq!(a.protocol, ProtocolArg::Adis16480);
        assert_eq!(a.port.timeout_ms, 200);
        let cli = Cli::try_parse_from([
            "magcal",
            "emulate",
            "--link",
            "/tmp/p",
            "--fault",
            "flash-fail",
            "--fault",
            "drop=0.1",
        ])
        .unwrap();
        let Command::Emulate(e) = cli.command else {
            panic!("not emulate")
        };
        assert_eq!(e.faults, ["flash-fail", "drop=0.1"]);
        assert_eq!(e.seed, 2026);
        assert!(Cli::try_parse_from(["magcal", "calibrate", "x", "--normalize", "det"]).is_err());
        assert!(
            Cli::try_parse_from([
                "magcal",
                "calibrate",
                "x",
                "--registers",
                "--normalize",
                "0.5"
            ])
            .is_ok()
        );
    }
}
