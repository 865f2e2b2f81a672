//! Reading a CSV in bounded memory, from a file, a pipe or standard input.
//!
//! The text is read in chunks of whole lines (about [`CHUNK_BYTES`] each);
//! each chunk is parsed by the CSV reader ([`crate::csv_input`]) behind the
//! header row, with the file's own line numbers, so every error names the
//! line it names when the file is read whole. The rows are kept exactly up
//! to `max_blocks` of them; beyond that they stream through the same
//! [`BlockReducer`] as a `log.bin` (one condensation rule for CSV, log.bin
//! and arrays: at most [`DEFAULT_MAX_BLOCKS`] block means of consecutive
//! samples). A condensed CSV loses its turn column (block means straddle
//! the turns' ends); its turns are detected again from the accelerometer
//! and gyro, as for a log.bin, and [`Samples::condensed`] records the
//! condensation (the calibration carries a warning).
//!
//! Peak memory is then a chunk plus the kept blocks, whatever the input's
//! length (measured in `crates/magcal-cli/tests/bounded_memory.rs`).
//!
//! [`DEFAULT_MAX_BLOCKS`]: magcal_core::reduce::DEFAULT_MAX_BLOCKS

use std::io::{BufRead, BufReader, Read};

use magcal_core::reduce::BlockReducer;

use crate::csv_input::{InputError, Samples, parse_chunk};

/// The bytes of whole lines parsed at a time.
pub const CHUNK_BYTES: usize = 1 << 20;

/// How a long CSV was condensed into block means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Condensed {
    /// Data rows read.
    pub rows: u64,
    /// Rows averaged into each block.
    pub block: usize,
}

impl Condensed {
    /// The warning a calibration of the condensed samples carries (the same
    /// words as a condensed log.bin's, so one code covers both).
    pub fn warning(&self, blocks: usize) -> String {
        format!(
            "the CSV's {} rows were averaged in blocks of {} consecutive rows \
             ({} blocks) to bound memory; noise figures are per block (about {:.1}x \
             smaller than per row); its turn column, if any, was replaced by turns \
             detected from the accelerometer and gyro",
            self.rows,
            self.block,
            blocks,
            (self.block as f64).sqrt()
        )
    }
}

/// Reads up to about `CHUNK_BYTES` of whole lines into `buf` (after what
/// it holds); returns the lines read and whether the input ended.
fn fill<R: BufRead>(r: &mut R, buf: &mut Vec<u8>, chunk: usize) -> Result<(u64, bool), InputError> {
    let mut lines = 0u64;
    let end = buf.len() + chunk;
    while buf.len() < end {
        let n = r.read_until(b'\n', buf).map_err(InputError::Read)?;
        if n == 0 {
            return Ok((lines, true));
        }
        lines += 1;
    }
    Ok((lines, false))
}

/// The header row of `bytes` ([`crate::csv_input::header_line`]) with its
/// newline; `None` when there is none yet.
fn header_row(bytes: &[u8], at_start: bool) -> Option<Vec<u8>> {
    let mut h = crate::csv_input::header_line(bytes, at_start)?.to_vec();
    if !h.ends_with(b"\n") {
        h.push(b'\n');
    }
    Some(h)
}

/// Begins the buffer of a chunk that does not start the input: a blank
/// line, then `header` (one line ending in `\n`, or empty), ahead of the
/// chunk's own lines. The csv crate strips a byte-order mark at the start
/// of what it parses; later in the input a mark is part of its line (a
/// line starting with one is not a comment, a header row keeps it), as in
/// the whole read, and the blank line (skipped) keeps the chunk's first
/// line — or a header row that starts with a mark — off the start.
/// Returns the lines put ahead, which [`parse_chunk`]'s line offset
/// subtracts: line `ahead + 1` of the buffer is the chunk's first.
fn begin_chunk(buf: &mut Vec<u8>, header: &[u8]) -> i64 {
    buf.push(b'\n');
    buf.extend_from_slice(header);
    1 + i64::from(!header.is_empty())
}

/// Where the rows go: kept exactly, then into block means.
struct Sink {
    max_blocks: usize,
    exact: Option<Samples>,
    reducer: Option<BlockReducer>,
    rows: u64,
    ignored_columns: Vec<String>,
    had_time: bool,
}

impl Sink {
    fn push_reduced(r: &mut BlockReducer, s: &Samples) {
        for (i, (&line, &mag)) in s.lines.iter().zip(&s.mag).enumerate() {
            r.push(
                line,
                s.time.as_ref().map_or(i as f64, |t| t[i]),
                mag,
                s.accel.as_ref().map(|a| a[i]),
                s.gyro.as_ref().map(|g| g[i]),
            );
        }
    }

    fn add(&mut self, mut s: Samples) {
        self.rows += s.mag.len() as u64;
        if let Some(r) = &mut self.reducer {
            Self::push_reduced(r, &s);
            return;
        }
        let held = self.exact.as_ref().map_or(0, Samples::len);
        if held + s.len() <= self.max_blocks {
            match &mut self.exact {
                Some(e) => append(e, s),
                None => self.exact = Some(s),
            }
            return;
        }
        let mut r = BlockReducer::new(self.max_blocks);
        if let Some(e) = self.exact.take() {
            Self::push_reduced(&mut r, &e);
            self.ignored_columns = e.ignored_columns;
            self.had_time = e.time.is_some();
        } else {
            self.ignored_columns = std::mem::take(&mut s.ignored_columns);
            self.had_time = s.time.is_some();
        }
        Self::push_reduced(&mut r, &s);
        self.reducer = Some(r);
    }

    fn finish(self) -> Samples {
        let Some(r) = self.reducer else {
            return self.exact.unwrap_or_default();
        };
        let out = r.finish();
        let mut s = Samples {
            mag: out.mag,
            accel: out.accel,
            gyro: out.gyro,
            time: self.had_time.then_some(out.time),
            lines: out.first,
            ignored_columns: self.ignored_columns,
            condensed: Some(Condensed {
                rows: self.rows,
                block: out.block,
            }),
            ..Samples::default()
        };
        if s.accel.is_some() || s.gyro.is_some() {
            s.turns = magcal_core::methods::detect::detect_turns(
                &s.mag,
                s.accel.as_deref(),
                s.gyro.as_deref(),
            )
            .ok()
            .filter(|d| !d.turns.is_empty())
            .map(|d| d.labels);
        }
        s
    }
}

fn append(to: &mut Samples, s: Samples) {
    to.mag.extend(s.mag);
    fn ext<T>(a: &mut Option<Vec<T>>, b: Option<Vec<T>>) {
        if let (Some(a), Some(b)) = (a.as_mut(), b) {
            a.extend(b);
        }
    }
    ext(&mut to.accel, s.accel);
    ext(&mut to.gyro, s.gyro);
    ext(&mut to.time, s.time);
    ext(&mut to.turns, s.turns);
    to.lines.extend(s.lines);
}

/// Reads a CSV for calibration in bounded memory: as
/// [`crate::csv_input::read`] for up to `max_blocks` data rows (the same
/// samples, lines and errors), condensed into at most `max_blocks` block
/// means beyond (module documentation).
///
/// # Errors
/// As [`crate::csv_input::read`], naming the file's line.
pub fn read_reduced<R: Read>(reader: R, max_blocks: usize) -> Result<Samples, InputError> {
    read_reduced_with(reader, max_blocks, CHUNK_BYTES)
}

/// [`read_reduced`] with chunks of about `chunk_bytes` (the tests and the
/// fuzz target use tiny ones to cross many chunk boundaries).
///
/// # Errors
/// As [`read_reduced`].
pub fn read_reduced_with<R: Read>(
    reader: R,
    max_blocks: usize,
    chunk_bytes: usize,
) -> Result<Samples, InputError> {
    let chunk_bytes = chunk_bytes.max(1);
    let mut r = BufReader::with_capacity(1 << 16, reader);
    // The first chunk that holds the header: parsed as it is (a file that
    // ends in it is read exactly as `csv_input::read` reads it). Chunks of
    // blank and comment lines before it are dropped, their lines counted.
    let mut first = Vec::new();
    let mut lines = 0u64;
    let mut eof;
    let mut header_line = 0;
    let mut first_at_start;
    let s0 = loop {
        first.clear();
        let before = lines;
        first_at_start = before == 0;
        let ahead = if first_at_start {
            0
        } else {
            begin_chunk(&mut first, &[])
        };
        let (n, end) = fill(&mut r, &mut first, chunk_bytes)?;
        lines += n;
        eof = end;
        match parse_chunk(&first, true, before as i64 - ahead) {
            Err(InputError::NoHeader) if !eof && header_row(&first, first_at_start).is_none() => {}
            Err(InputError::NoDataRows { header_line: h }) if !eof => {
                header_line = h;
                break None;
            }
            other => break Some(other?),
        }
    };
    if eof {
        // (`s0` is `Some`: a `None` needs more input.)
        return s0.ok_or(InputError::NoDataRows { header_line });
    }
    let header = header_row(&first, first_at_start).unwrap_or_default();
    drop(first);
    let mut sink = Sink {
        max_blocks: max_blocks.max(2),
        exact: None,
        reducer: None,
        rows: 0,
        ignored_columns: Vec::new(),
        had_time: false,
    };
    if let Some(s) = s0 {
        sink.add(s);
    }
    let mut buf = Vec::with_capacity(chunk_bytes.min(CHUNK_BYTES) + header.len() + 4096);
    while !eof {
        buf.clear();
        let ahead = begin_chunk(&mut buf, &header);
        let before = lines;
        let (n, end) = fill(&mut r, &mut buf, chunk_bytes)?;
        lines += n;
        eof = end;
        match parse_chunk(&buf, true, before as i64 - ahead) {
            Ok(s) => sink.add(s),
            // Only blank or comment lines in this chunk.
            Err(InputError::NoDataRows { .. }) => {}
            Err(e) => return Err(e),
        }
    }
    if sink.rows == 0 {
        return Err(InputError::NoDataRows { header_line });
    }
    Ok(sink.finish())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(rows: usize) -> String {
        let mut t = String::from("# comment\nt,mx,my,mz,turn\n");
        for i in 0..rows {
            let a = i as f64 * 0.001;
            t.push_str(&format!("{a},{},{},0.3,z\n", a.cos(), a.sin()));
        }
        t
    }

    #[test]
    fn long_inputs_read_in_chunks_give_the_whole_read() {
        // ~3 chunks, kept exactly (no condensation): identical to a whole read.
        let t = text(60_000);
        assert!(t.len() > 2 * CHUNK_BYTES);
        let whole = crate::csv_input::read(t.as_bytes()).unwrap();
        let streamed = read_reduced(t.as_bytes(), 1 << 20).unwrap();
        assert_eq!(streamed, whole);
        assert_eq!(streamed.lines[59_999], 60_002);
    }

    #[test]
    fn errors_name_the_files_line_in_a_later_chunk() {
        let mut t = text(60_000);
        t.push_str("9,1,two,3,z\n");
        let e = read_reduced(t.as_bytes(), 1 << 20).unwrap_err();
        assert!(
            matches!(e, InputError::BadNumber { line: 60_003, .. }),
            "{e:?}"
        );
    }

    #[test]
    fn beyond_the_limit_rows_are_condensed() {
        let t = text(60_000);
        let s = read_reduced(t.as_bytes(), 1000).unwrap();
        let c = s.condensed.unwrap();
        assert_eq!(c.rows, 60_000);
        assert_eq!(c.block, 64);
        assert_eq!(s.mag.len(), 60_000usize.div_ceil(64));
        assert_eq!(s.lines[1], 3 + 64);
        assert!(s.turns.is_none());
        // the block mean of the first 64 rows
        let m: f64 = (0..64).map(|i| (i as f64 * 0.001).cos()).sum::<f64>() / 64.0;
        assert!((s.mag[0][0] - m).abs() < 1e-12);
        assert!(c.warning(s.mag.len()).contains("averaged in blocks of 64"));
    }
}
