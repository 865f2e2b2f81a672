//! Reading magnetometer logs from CSV (the format is documented in
//! `docs/cli.md`).
//!
//! - The first row that is not a comment is the header; it names the
//!   columns. Names are trimmed and compared case-insensitively.
//! - `mx,my,mz` are required. `t`, `ax,ay,az`, `gx,gy,gz` and `turn` are
//!   optional; a triplet counts only when all three of its columns are
//!   present. Every other column is ignored (and listed in
//!   [`Samples::ignored_columns`]).
//! - Lines whose first character is `#` are comments; blank lines are
//!   skipped; fields are trimmed.
//! - The separator is a comma; a header row without commas but with
//!   semicolons or tabs sets `;` or tab instead. With `;`, a decimal comma
//!   (`0,52`) is read as a decimal point.
//! - Numbers are anything Rust's `f64` parser accepts (`nan` and `inf`
//!   too), but a non-finite magnetometer value is refused with its line
//!   number ([`InputError::NonFiniteMag`]), since a calibration cannot use it.
//! - `turn` holds `x`, `y`, `z` (either case) or nothing.
//!
//! Units are whatever the file uses, as long as they are consistent: the
//! calibration's offset comes out in the magnetometer's units.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use magcal_core::Axis;
use magcal_core::methods::Input;

/// The columns that must be present.
pub const REQUIRED_COLUMNS: [&str; 3] = ["mx", "my", "mz"];

/// Every column name the reader understands, in the order of the
/// documentation.
pub const KNOWN_COLUMNS: [&str; 11] = [
    "t", "mx", "my", "mz", "ax", "ay", "az", "gx", "gy", "gz", "turn",
];

/// Everything that can be wrong with an input file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InputError {
    /// The file could not be opened.
    #[error("cannot open {}: {source}", path.display())]
    Open {
        /// The path given.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },

    /// The file could not be read.
    #[error("read error: {0}")]
    Read(std::io::Error),

    /// The CSV layer failed (invalid UTF-8, for instance). Its message is
    /// this error's, so it is not also given as the source (it would be
    /// printed twice).
    #[error("{0}")]
    Csv(csv::Error),

    /// A field is not UTF-8 text (a binary file, or text saved in another
    /// encoding such as Latin-1).
    #[error(
        "line {line}: not UTF-8 text: save the file as UTF-8 (or plain ASCII) text; a binary file is not a CSV"
    )]
    NotUtf8 {
        /// Line in the file (1-based).
        line: u64,
        /// The field (1-based) holding the bad bytes, as the csv crate
        /// counts them (not in the message: a streamed read of the same
        /// line may count differently).
        field: u64,
    },

    /// A row has a different number of fields than the header.
    #[error(
        "line {line}: {found} fields where the header row has {expected}: every row needs one field per column (leave a field empty, not out)"
    )]
    RaggedRow {
        /// Line in the file (1-based).
        line: u64,
        /// Fields in the header row.
        expected: u64,
        /// Fields in this row.
        found: u64,
    },

    /// A header row, but no data row after it.
    #[error(
        "the file has a header row (line {header_line}) but no data rows: record samples (one row per reading) under the header"
    )]
    NoDataRows {
        /// Line of the header row (1-based).
        header_line: u64,
    },

    /// No header row.
    #[error(
        "the file has no header row: the first line that is not a comment must name the columns (mx, my and mz are required)"
    )]
    NoHeader,

    /// Required columns are missing.
    #[error(
        "missing required column{} {}: the header row names {} (mx, my and mz are required, ax, ay and az for --sensor accel; names are case-insensitive)",
        if missing.len() == 1 { "" } else { "s" },
        missing.join(", "),
        found_list(found)
    )]
    MissingColumns {
        /// The required columns not found.
        missing: Vec<&'static str>,
        /// The column names the header row holds, as written.
        found: Vec<String>,
    },

    /// A column the reader uses appears twice.
    #[error("line {line}: the header names column '{name}' twice: keep one of them")]
    DuplicateColumn {
        /// The column name (lower case).
        name: &'static str,
        /// Line of the header row.
        line: u64,
    },

    /// A field is not a number.
    #[error("line {line}, column {column}: '{text}' is not a number")]
    BadNumber {
        /// Line in the file (1-based, comments and blank lines counted).
        line: u64,
        /// Column name.
        column: &'static str,
        /// The text found.
        text: String,
    },

    /// A `turn` field is not `x`, `y`, `z` or empty.
    #[error("line {line}, column turn: '{text}' is not a turn label (x, y, z or empty)")]
    BadTurn {
        /// Line in the file (1-based).
        line: u64,
        /// The text found.
        text: String,
    },

    /// A magnetometer value is NaN or infinite.
    #[error(
        "line {line}, column {column}: the magnetometer reading is {value}: repair or remove that line (a dropped reading, a logging error) and run again"
    )]
    NonFiniteMag {
        /// Line in the file (1-based).
        line: u64,
        /// Column name (`mx`, `my` or `mz`).
        column: &'static str,
        /// The value read.
        value: f64,
    },
}

fn found_list(found: &[String]) -> String {
    if found.is_empty() || found.iter().all(|s| s.is_empty()) {
        "no columns".to_string()
    } else {
        found.join(", ")
    }
}

impl InputError {
    /// The process exit code this error calls for: 1 when the data cannot
    /// be calibrated (a non-finite reading), 2 for a file that cannot be
    /// read or does not have the documented format.
    pub fn exit_code(&self) -> u8 {
        match self {
            InputError::NonFiniteMag { .. } | InputError::NoDataRows { .. } => 1,
            _ => 2,
        }
    }
}

/// The samples of one log, column by column.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Samples {
    /// Magnetometer readings `mx, my, mz`, in the file's units.
    pub mag: Vec<[f64; 3]>,
    /// Accelerometer readings `ax, ay, az`, if all three columns exist.
    pub accel: Option<Vec<[f64; 3]>>,
    /// Gyroscope readings `gx, gy, gz`, if all three columns exist.
    pub gyro: Option<Vec<[f64; 3]>>,
    /// Time stamps `t`, if the column exists.
    pub time: Option<Vec<f64>>,
    /// Turn labels, if the `turn` column exists (`None` for an empty field).
    pub turns: Option<Vec<Option<Axis>>>,
    /// The file line (1-based) each sample came from.
    pub lines: Vec<u64>,
    /// Header names that were not used, as written in the file.
    pub ignored_columns: Vec<String>,
    /// How a long CSV was condensed into block means on the way in
    /// ([`crate::csv_stream`]); `None` when every row is a sample.
    pub condensed: Option<crate::csv_stream::Condensed>,
    /// The kind of input (messages name a CSV's lines, a log.bin's
    /// records).
    pub kind: magcal_core::methods::channels::InputKind,
}

impl Samples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.mag.len()
    }

    /// `true` when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.mag.is_empty()
    }

    /// The core's view of these samples (borrowed, no copies).
    pub fn input(&self) -> Input<'_> {
        let mut input = Input::new(&self.mag);
        input.turns = self.turns.as_deref();
        input.accel = self.accel.as_deref();
        input.gyro = self.gyro.as_deref();
        input.time = self.time.as_deref();
        input.origin = magcal_core::methods::channels::Origin {
            kind: self.kind,
            positions: (self.lines.len() == self.mag.len()).then_some(&self.lines[..]),
        };
        input
    }
}

/// Reads the CSV file at `path`.
///
/// # Errors
/// [`InputError::Open`] if the file cannot be opened, otherwise as
/// [`read`].
pub fn read_path(path: &Path) -> Result<Samples, InputError> {
    let file = File::open(path).map_err(|source| InputError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    read(std::io::BufReader::new(file))
}

/// Column indices of the fields the reader uses.
#[derive(Default)]
struct Layout {
    index: [Option<usize>; KNOWN_COLUMNS.len()],
}

impl Layout {
    fn get(&self, name: &str) -> Option<usize> {
        let k = KNOWN_COLUMNS.iter().position(|c| *c == name)?;
        self.index[k]
    }

    fn triplet(&self, names: [&str; 3]) -> Option<[usize; 3]> {
        Some([
            self.get(names[0])?,
            self.get(names[1])?,
            self.get(names[2])?,
        ])
    }
}

/// Reads CSV text (see the module documentation for the format).
///
/// # Errors
/// [`InputError`] naming the line and column of the first problem.
///
/// # Examples
/// ```
/// let text = "# a comment\nt,MX,my,mz,qw,turn\n0,1,2,3,1,z\n0.1,1.5,2,3,1,\n";
/// let s = magcal_io::csv_input::read(text.as_bytes()).unwrap();
/// assert_eq!(s.mag, vec![[1.0, 2.0, 3.0], [1.5, 2.0, 3.0]]);
/// assert_eq!(s.turns, Some(vec![Some(magcal_core::Axis::Z), None]));
/// assert_eq!(s.lines, vec![3, 4]);
/// assert_eq!(s.ignored_columns, vec!["qw".to_string()]);
/// ```
pub fn read<R: Read>(mut reader: R) -> Result<Samples, InputError> {
    let mut bytes = Vec::new();
    reader.read_to_end(&mut bytes).map_err(InputError::Read)?;
    parse(&bytes, true)
}

/// Reads a CSV for the accelerometer calibration: as [`read_path`], but
/// the magnetometer columns are optional (when absent, [`Samples::mag`] is
/// empty) and `ax,ay,az` are required.
///
/// # Errors
/// As [`read_path`]; [`InputError::MissingColumns`] naming `ax, ay, az`.
pub fn read_path_accel(path: &Path) -> Result<Samples, InputError> {
    let mut file = File::open(path).map_err(|source| InputError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let mut bytes = Vec::new();
    file.read_to_end(&mut bytes).map_err(InputError::Read)?;
    parse(&bytes, false)
}

/// Maps csv record positions to file lines.
///
/// The csv crate reports the position where it *started scanning* for a
/// record, before the blank and comment lines it skipped; this finds the
/// record's own first line.
struct LineIndex<'a> {
    bytes: &'a [u8],
    newlines: Vec<usize>,
    /// Lines of the input before `bytes` (a chunk of a streamed file).
    offset: i64,
}

impl<'a> LineIndex<'a> {
    fn new(bytes: &'a [u8], offset: i64) -> Self {
        let newlines = bytes
            .iter()
            .enumerate()
            .filter(|(_, b)| **b == b'\n')
            .map(|(i, _)| i)
            .collect();
        LineIndex {
            bytes,
            newlines,
            offset,
        }
    }

    fn line(&self, pos: Option<&csv::Position>) -> u64 {
        let Some(pos) = pos else { return 0 };
        let mut b = usize::try_from(pos.byte()).unwrap_or(usize::MAX);
        // A byte-order mark starting the input is not part of a line (the
        // csv crate may place the first record's start before it).
        if b < 3 && self.bytes.starts_with(b"\xEF\xBB\xBF") {
            b = 3;
        }
        loop {
            match self.bytes.get(b) {
                Some(b'\r' | b'\n') => b += 1,
                Some(b'#') => {
                    b = match self.newlines.binary_search(&b) {
                        Ok(i) | Err(i) => self.newlines.get(i).map_or(self.bytes.len(), |n| n + 1),
                    }
                }
                _ => break,
            }
        }
        (1 + self.offset + self.newlines.partition_point(|&n| n < b) as i64).max(0) as u64
    }

    /// The csv error, with ragged rows reported at their true line.
    fn error(&self, err: csv::Error) -> InputError {
        match err.kind() {
            csv::ErrorKind::UnequalLengths {
                pos,
                expected_len,
                len,
            } => InputError::RaggedRow {
                line: self.line(pos.as_ref()),
                expected: *expected_len,
                found: *len,
            },
            csv::ErrorKind::Utf8 { pos, err } => InputError::NotUtf8 {
                line: self.line(pos.as_ref()),
                field: err.field() as u64 + 1,
            },
            _ => InputError::Csv(err),
        }
    }
}

/// The header row of `bytes`: the first line that is neither blank nor a
/// comment, as the csv crate reads them — a comment is a line whose first
/// byte is `#` (not one indented by blanks), a blank line holds only
/// whitespace. `at_start`: `bytes` begin the input, where a byte-order
/// mark is not part of the first line (elsewhere it is, as for the csv
/// crate: a line starting with one is not a comment). `None` when there
/// is no such line.
pub(crate) fn header_line(bytes: &[u8], at_start: bool) -> Option<&[u8]> {
    bytes
        .split_inclusive(|b| *b == b'\n')
        .enumerate()
        .map(|(i, l)| {
            if i == 0 && at_start {
                l.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(l)
            } else {
                l
            }
        })
        .find(|l| !l.trim_ascii().is_empty() && l.first() != Some(&b'#'))
}

/// The separator: `,` unless the header row ([`header_line`]) has none
/// but has `;` or a tab.
fn delimiter(bytes: &[u8]) -> u8 {
    let header = header_line(bytes, true).unwrap_or(b"");
    if header.contains(&b',') {
        b','
    } else if header.contains(&b';') {
        b';'
    } else if header.contains(&b'\t') {
        b'\t'
    } else {
        b','
    }
}

fn parse(bytes: &[u8], require_mag: bool) -> Result<Samples, InputError> {
    parse_chunk(bytes, require_mag, 0)
}

/// [`parse`] of a chunk of a streamed file whose line 1 is the input's line
/// `line_offset + 1` ([`crate::csv_stream`]; negative when the chunk
/// starts with lines that are not the input's).
pub(crate) fn parse_chunk(
    bytes: &[u8],
    require_mag: bool,
    line_offset: i64,
) -> Result<Samples, InputError> {
    let lines = LineIndex::new(bytes, line_offset);
    let delim = delimiter(bytes);
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .delimiter(delim)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_reader(bytes);

    let mut records = rdr.records();
    let header = match records.next() {
        Some(h) => h.map_err(|e| lines.error(e))?,
        None => return Err(InputError::NoHeader),
    };
    let header_line = lines.line(header.position());
    // A byte-order mark is not part of the first name, also where the
    // header row follows comment lines (the csv crate strips one only at
    // the very start of the input).
    let header: csv::StringRecord = header
        .iter()
        .enumerate()
        .map(|(i, f)| {
            if i == 0 {
                f.trim_start_matches('\u{feff}')
            } else {
                f
            }
        })
        .collect();
    // A first row of numbers is data, not a header.
    if header
        .iter()
        .all(|f| !f.is_empty() && f.replace(',', ".").parse::<f64>().is_ok())
    {
        return Err(InputError::NoHeader);
    }

    let mut layout = Layout::default();
    let mut ignored = Vec::new();
    for (i, raw) in header.iter().enumerate() {
        let lower = raw.to_ascii_lowercase();
        match KNOWN_COLUMNS.iter().position(|c| *c == lower) {
            Some(k) => {
                if layout.index[k].is_some() {
                    return Err(InputError::DuplicateColumn {
                        name: KNOWN_COLUMNS[k],
                        line: header_line,
                    });
                }
                layout.index[k] = Some(i);
            }
            None => ignored.push(raw.to_string()),
        }
    }

    let required: &[&'static str] = if require_mag {
        &REQUIRED_COLUMNS
    } else {
        &["ax", "ay", "az"]
    };
    let missing: Vec<&'static str> = required
        .iter()
        .copied()
        .filter(|c| layout.get(c).is_none())
        .collect();
    if !missing.is_empty() {
        return Err(InputError::MissingColumns {
            missing,
            found: header.iter().map(str::to_string).collect(),
        });
    }

    let mag_cols = layout.triplet(["mx", "my", "mz"]);
    let accel_cols = layout.triplet(["ax", "ay", "az"]);
    let gyro_cols = layout.triplet(["gx", "gy", "gz"]);
    let time_col = layout.get("t");
    let turn_col = layout.get("turn");
    // Columns of an incomplete triplet are not used: say so.
    for (cols, names) in [
        (accel_cols, ["ax", "ay", "az"]),
        (gyro_cols, ["gx", "gy", "gz"]),
    ] {
        if cols.is_none() {
            for n in names {
                if let Some(i) = layout.get(n) {
                    ignored.push(header[i].to_string());
                }
            }
        }
    }

    let mut s = Samples {
        accel: accel_cols.map(|_| Vec::new()),
        gyro: gyro_cols.map(|_| Vec::new()),
        time: time_col.map(|_| Vec::new()),
        turns: turn_col.map(|_| Vec::new()),
        ignored_columns: ignored,
        kind: magcal_core::methods::channels::InputKind::Csv,
        ..Samples::default()
    };

    for record in records {
        let record = record.map_err(|e| lines.error(e))?;
        let line = lines.line(record.position());
        let number = |col: usize, name: &'static str| -> Result<f64, InputError> {
            let text = record.get(col).unwrap_or("");
            let parsed = if delim == b';' && text.contains(',') {
                text.replacen(',', ".", 1).parse::<f64>()
            } else {
                text.parse::<f64>()
            };
            parsed.map_err(|_| InputError::BadNumber {
                line,
                column: name,
                text: text.to_string(),
            })
        };
        let triplet = |cols: [usize; 3], names: [&'static str; 3]| {
            Ok::<_, InputError>([
                number(cols[0], names[0])?,
                number(cols[1], names[1])?,
                number(cols[2], names[2])?,
            ])
        };

        if let Some(mag_cols) = mag_cols {
            let m = triplet(mag_cols, ["mx", "my", "mz"])?;
            for (k, v) in m.iter().enumerate() {
                if !v.is_finite() {
                    return Err(InputError::NonFiniteMag {
                        line,
                        column: REQUIRED_COLUMNS[k],
                        value: *v,
                    });
                }
            }
            s.mag.push(m);
        }
        if let (Some(cols), Some(out)) = (accel_cols, s.accel.as_mut()) {
            out.push(triplet(cols, ["ax", "ay", "az"])?);
        }
        if let (Some(cols), Some(out)) = (gyro_cols, s.gyro.as_mut()) {
            out.push(triplet(cols, ["gx", "gy", "gz"])?);
        }
        if let (Some(col), Some(out)) = (time_col, s.time.as_mut()) {
            out.push(number(col, "t")?);
        }
        if let (Some(col), Some(out)) = (turn_col, s.turns.as_mut()) {
            let text = record.get(col).unwrap_or("");
            let axis =
                Axis::parse_label(text).map_err(|text| InputError::BadTurn { line, text })?;
            out.push(axis);
        }
        s.lines.push(line);
    }
    if s.lines.is_empty() {
        return Err(InputError::NoDataRows { header_line });
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_str(text: &str) -> Result<Samples, InputError> {
        read(text.as_bytes())
    }

    #[test]
    fn reads_all_columns_with_comments_and_extras() {
        let text = "\
# units: gauss
# second comment
T , MX,my,mz,ax,ay,az,gx,gy,gz,turn,qw,qx

0.0,0.1,0.2,0.3,0,0,1,0.01,0.02,0.03,x,1,0
# inline comment line
0.5,-0.1,-0.2,-0.3,0,0,-1,0,0,0, Y ,1,0
1.0,1e-3,nan,inf,0,0,1,0,0,0,,1,0
";
        let err = read_str(text).unwrap_err();
        // non-finite magnetometer value refused with its line
        assert!(
            matches!(
                err,
                InputError::NonFiniteMag {
                    line: 8,
                    column: "my",
                    ..
                }
            ),
            "{err}"
        );
        assert_eq!(err.exit_code(), 1);
        assert!(err.to_string().contains("line 8"), "{err}");
        assert!(err.to_string().contains("remove"), "{err}");

        let text = text.replace("nan,inf", "0.2,0.3");
        let s = read_str(&text).unwrap();
        assert_eq!(s.len(), 3);
        assert_eq!(s.mag[1], [-0.1, -0.2, -0.3]);
        assert_eq!(s.accel.as_ref().unwrap()[1], [0.0, 0.0, -1.0]);
        assert_eq!(s.gyro.as_ref().unwrap()[0], [0.01, 0.02, 0.03]);
        assert_eq!(s.time, Some(vec![0.0, 0.5, 1.0]));
        assert_eq!(s.turns, Some(vec![Some(Axis::X), Some(Axis::Y), None]));
        assert_eq!(s.lines, vec![5, 7, 8]);
        assert_eq!(s.ignored_columns, vec!["qw", "qx"]);
        let input = s.input();
        assert_eq!(input.mag.len(), 3);
        assert!(input.turns.is_some() && input.accel.is_some() && input.gyro.is_some());
        assert!(input.time.is_some());
    }

    #[test]
    fn only_mag_columns() {
        let s = read_str("mx,my,mz\n1,2,3\n").unwrap();
        assert_eq!(s.mag, vec![[1.0, 2.0, 3.0]]);
        assert!(s.accel.is_none() && s.gyro.is_none() && s.time.is_none());
        assert!(s.turns.is_none());
        let input = s.input();
        assert!(input.turns.is_none() && input.accel.is_none());
    }

    #[test]
    fn incomplete_triplet_is_ignored() {
        let s = read_str("mx,my,mz,ax,ay\n1,2,3,4,5\n").unwrap();
        assert!(s.accel.is_none());
        assert_eq!(s.ignored_columns, vec!["ax", "ay"]);
    }

    #[test]
    fn nan_in_optional_columns_parses() {
        let s = read_str("t,mx,my,mz,ax,ay,az\nnan,1,2,3,NaN,-inf,0\n").unwrap();
        assert!(s.time.unwrap()[0].is_nan());
        assert!(s.accel.unwrap()[0][1].is_infinite());
    }

    #[test]
    fn missing_columns_named() {
        let err = read_str("t,mx,MY,qw\n0,1,2,3\n").unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, InputError::MissingColumns { .. }));
        assert_eq!(err.exit_code(), 2);
        assert!(msg.contains("missing required column mz"), "{msg}");
        assert!(msg.contains("t, mx, MY, qw"), "{msg}");

        let err = read_str("a,b\n").unwrap_err();
        assert!(err.to_string().contains("columns mx, my, mz"), "{err}");
    }

    /// A byte-order mark before a header row that follows comments (found
    /// by the csv fuzz target): names read, a row of numbers is no header
    /// — the same as the streamed reader.
    #[test]
    fn a_bom_after_comments_is_not_part_of_the_header() {
        let s = read_str("# c\n\u{feff}mx,my,mz\n1,2,3\n").unwrap();
        assert_eq!(s.mag, vec![[1.0, 2.0, 3.0]]);
        assert!(matches!(
            read_str("# c\n\u{feff}0.06,1,2\n1,2,3\n"),
            Err(InputError::NoHeader)
        ));
        let text = "# c\n\u{feff}0.06,1,2\n1,2,3\n";
        let streamed = crate::csv_stream::read_reduced_with(text.as_bytes(), 1 << 20, 7);
        assert!(
            matches!(streamed, Err(InputError::NoHeader)),
            "{streamed:?}"
        );
    }

    /// A byte-order mark at the start of a later line (files joined with
    /// `cat`) makes that line no comment, read whole or streamed (found by
    /// the csv fuzz target).
    #[test]
    fn a_bom_starting_a_later_line_is_part_of_it_whole_and_streamed() {
        let text = "# a\n\u{feff}# b\nmx,my,mz\n1,2,3\n";
        let whole = read_str(text);
        let streamed = crate::csv_stream::read_reduced_with(text.as_bytes(), 1 << 20, 7);
        assert_eq!(
            whole.as_ref().map_err(ToString::to_string),
            streamed.as_ref().map_err(ToString::to_string)
        );
        assert!(whole.is_err(), "{whole:?}");
    }

    #[test]
    fn empty_file() {
        assert!(matches!(read_str(""), Err(InputError::NoHeader)));
        assert!(matches!(
            read_str("# only a comment\n\n"),
            Err(InputError::NoHeader)
        ));
    }

    #[test]
    fn header_only_is_no_data_rows() {
        let e = read_str("# c\nmx,my,mz\n").unwrap_err();
        assert!(
            matches!(e, InputError::NoDataRows { header_line: 2 }),
            "{e}"
        );
        assert!(e.to_string().contains("no data rows"), "{e}");
        assert_eq!(e.exit_code(), 1);
    }

    #[test]
    fn a_first_row_of_numbers_is_no_header() {
        let e = read_str("0.000000,-0.0361,0.52\n0.1,0.2,0.3\n").unwrap_err();
        assert!(matches!(e, InputError::NoHeader), "{e}");
        assert!(
            e.to_string().starts_with("the file has no header row"),
            "{e}"
        );
    }

    #[test]
    fn semicolons_with_decimal_commas_and_tabs_are_read() {
        let s = read_str("mx;my;mz\n0,5;-1,25;3\n1e-3;2;3,0\n").unwrap();
        assert_eq!(s.mag, vec![[0.5, -1.25, 3.0], [1e-3, 2.0, 3.0]]);
        let s = read_str("mx\tmy\tmz\n0.5\t-1.25\t3\n").unwrap();
        assert_eq!(s.mag, vec![[0.5, -1.25, 3.0]]);
        // A bad value still names its line and column.
        let e = read_str("mx;my;mz\n0,5;x;3\n").unwrap_err();
        assert_eq!(e.to_string(), "line 2, column my: 'x' is not a number");
    }

    #[test]
    fn bad_number_names_line_and_column() {
        let err = read_str("# c\nmx,my,mz\n1,2,3\n1,x2,3\n").unwrap_err();
        assert_eq!(err.to_string(), "line 4, column my: 'x2' is not a number");
        assert_eq!(err.exit_code(), 2);
        let err = read_str("mx,my,mz,t\n1,2,3,\n").unwrap_err();
        assert_eq!(err.to_string(), "line 2, column t: '' is not a number");
    }

    #[test]
    fn bad_turn_label() {
        let err = read_str("mx,my,mz,turn\n1,2,3,w\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "line 2, column turn: 'w' is not a turn label (x, y, z or empty)"
        );
    }

    #[test]
    fn duplicate_column() {
        let err = read_str("mx,my,mz,MX\n1,2,3,4\n").unwrap_err();
        assert!(matches!(
            err,
            InputError::DuplicateColumn {
                name: "mx",
                line: 1
            }
        ));
    }

    #[test]
    fn ragged_row_is_an_error_with_its_line() {
        let err = read_str("mx,my,mz\n1,2,3\n\n# c\n1,2\n").unwrap_err();
        assert!(
            matches!(
                err,
                InputError::RaggedRow {
                    line: 5,
                    expected: 3,
                    found: 2
                }
            ),
            "{err}"
        );
        assert!(
            err.to_string()
                .starts_with("line 5: 2 fields where the header row has 3"),
            "{err}"
        );
    }

    #[test]
    fn line_numbers_count_comments_and_blank_lines() {
        let text = "\r\n# c\r\n\r\nmx,my,mz\r\n\r\n# c\r\n1,2,3\r\n#\r\n1,2,x\r\n";
        let err = read_str(text).unwrap_err();
        assert_eq!(err.to_string(), "line 9, column mz: 'x' is not a number");
        let s = read_str(&text.replace(",x", ",4")).unwrap();
        assert_eq!(s.lines, vec![7, 9]);
        let err = read_str("mx,my,mz,MX\n").unwrap_err();
        assert!(matches!(err, InputError::DuplicateColumn { line: 1, .. }));
        let err = read_str("# c\n\nmx,my,mz,mx\n").unwrap_err();
        assert!(matches!(err, InputError::DuplicateColumn { line: 3, .. }));
    }

    #[test]
    fn crlf_line_endings() {
        let s = read_str("mx,my,mz\r\n1,2,3\r\n4,5,6\r\n").unwrap();
        assert_eq!(s.mag, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(s.lines, vec![2, 3]);
    }
}
