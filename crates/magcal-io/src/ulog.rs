//! A reader of PX4 ULog files (`.ulg`): the header, the definitions
//! (`F` formats, `I`/`M` information, `P` parameters, `A` subscriptions)
//! and the `D` data messages, decoded field by field through their formats
//! (nested types, arrays, `_padding` fields).
//!
//! Written for magcal rather than taken from crates.io (`px4-ulog` 0.6.1,
//! `yule_log` 0.4.0 were checked): it borrows the bytes it reads, every
//! length is validated against the message (a message is at most 65 535
//! bytes, so no allocation exceeds the input), nested formats are resolved
//! with a depth limit, and every defect is an [`ULogError`], never a panic.
//! Unknown message types are skipped, as the specification asks; a file
//! that ends inside a message is read up to it ([`ULog::truncated`]).
//!
//! The format: <https://docs.px4.io/main/en/dev_log/ulog_file_format.html>.

use std::collections::HashMap;

/// The file magic: `"ULog"`, then `01 12 35`.
pub const MAGIC: [u8; 7] = [0x55, 0x4C, 0x6F, 0x67, 0x01, 0x12, 0x35];
/// How deep nested formats may go.
pub const MAX_NESTING: usize = 8;

/// Why a ULog file cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ULogError {
    /// The file does not start with the 16-byte ULog header.
    #[error("not a ULog file: the 16-byte header (ULog magic, version, time stamp) is missing")]
    BadHeader,
    /// A format definition cannot be parsed.
    #[error("ULog format definition at byte {offset} is malformed: {reason}")]
    BadFormat {
        /// Byte offset of the message.
        offset: usize,
        /// Why.
        reason: String,
    },
    /// A message is shorter than its fixed fields.
    #[error("ULog message '{kind}' at byte {offset} is too short ({len} bytes)")]
    ShortMessage {
        /// The message type character.
        kind: char,
        /// Byte offset.
        offset: usize,
        /// Its length.
        len: usize,
    },
    /// A subscription names a format that is not defined.
    #[error("ULog subscription to '{name}' at byte {offset}: no such format is defined")]
    UnknownTopic {
        /// The topic.
        name: String,
        /// Byte offset.
        offset: usize,
    },
}

/// A primitive field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prim {
    /// `int8_t`
    I8,
    /// `uint8_t`
    U8,
    /// `int16_t`
    I16,
    /// `uint16_t`
    U16,
    /// `int32_t`
    I32,
    /// `uint32_t`
    U32,
    /// `int64_t`
    I64,
    /// `uint64_t`
    U64,
    /// `float`
    F32,
    /// `double`
    F64,
    /// `bool`
    Bool,
    /// `char`
    Char,
}

impl Prim {
    fn parse(s: &str) -> Option<Prim> {
        Some(match s {
            "int8_t" => Prim::I8,
            "uint8_t" => Prim::U8,
            "int16_t" => Prim::I16,
            "uint16_t" => Prim::U16,
            "int32_t" => Prim::I32,
            "uint32_t" => Prim::U32,
            "int64_t" => Prim::I64,
            "uint64_t" => Prim::U64,
            "float" => Prim::F32,
            "double" => Prim::F64,
            "bool" => Prim::Bool,
            "char" => Prim::Char,
            _ => return None,
        })
    }

    /// Size in bytes.
    pub fn size(self) -> usize {
        match self {
            Prim::I8 | Prim::U8 | Prim::Bool | Prim::Char => 1,
            Prim::I16 | Prim::U16 => 2,
            Prim::I32 | Prim::U32 | Prim::F32 => 4,
            Prim::I64 | Prim::U64 | Prim::F64 => 8,
        }
    }

    /// The value at the start of `b` (`None` when `b` is too short).
    pub fn read(self, b: &[u8]) -> Option<f64> {
        let a = |n: usize| b.get(..n);
        Some(match self {
            Prim::I8 => a(1)?[0] as i8 as f64,
            Prim::U8 | Prim::Bool | Prim::Char => a(1)?[0] as f64,
            Prim::I16 => i16::from_le_bytes(a(2)?.try_into().ok()?) as f64,
            Prim::U16 => u16::from_le_bytes(a(2)?.try_into().ok()?) as f64,
            Prim::I32 => i32::from_le_bytes(a(4)?.try_into().ok()?) as f64,
            Prim::U32 => u32::from_le_bytes(a(4)?.try_into().ok()?) as f64,
            Prim::I64 => i64::from_le_bytes(a(8)?.try_into().ok()?) as f64,
            Prim::U64 => u64::from_le_bytes(a(8)?.try_into().ok()?) as f64,
            Prim::F32 => f32::from_le_bytes(a(4)?.try_into().ok()?) as f64,
            Prim::F64 => f64::from_le_bytes(a(8)?.try_into().ok()?),
        })
    }
}

/// A flattened primitive field of a format: `x`, `magnetometer_ga[0]`,
/// `nested.field` (pyulog's naming).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// The flattened name.
    pub name: String,
    /// Its type.
    pub prim: Prim,
    /// Byte offset within the message payload (after the `msg_id`).
    pub offset: usize,
}

/// A format with its fields flattened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Format {
    /// The name.
    pub name: String,
    /// Its primitive fields in order (padding left out).
    pub fields: Vec<Field>,
    /// Its size in bytes, padding included.
    pub size: usize,
}

impl Format {
    /// The field called `name`.
    pub fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// A subscription (`A` message) with its data messages.
#[derive(Debug, Clone)]
pub struct Topic<'a> {
    /// The topic's name.
    pub name: String,
    /// Its instance (`multi_id`).
    pub multi_id: u8,
    /// The format (shared by all instances).
    pub format: std::rc::Rc<Format>,
    /// Each data message's payload (after the `msg_id`), in file order.
    pub data: Vec<&'a [u8]>,
}

impl Topic<'_> {
    /// Field `name` of every message, `None` when the topic has no such
    /// field; a message too short for it gives NaN.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let f = self.format.field(name)?;
        Some(
            self.data
                .iter()
                .map(|d| {
                    d.get(f.offset..)
                        .and_then(|b| f.prim.read(b))
                        .unwrap_or(f64::NAN)
                })
                .collect(),
        )
    }

    /// The `timestamp` field (µs) of every message, exact.
    pub fn timestamps(&self) -> Option<Vec<u64>> {
        let f = self.format.field("timestamp")?;
        if f.prim != Prim::U64 {
            return None;
        }
        Some(
            self.data
                .iter()
                .map(|d| {
                    d.get(f.offset..f.offset + 8)
                        .and_then(|b| b.try_into().ok())
                        .map(u64::from_le_bytes)
                        .unwrap_or(0)
                })
                .collect(),
        )
    }
}

/// A parameter's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// `int32_t`
    Int(i32),
    /// `float`
    Float(f32),
}

impl ParamValue {
    /// As a number.
    pub fn as_f64(self) -> f64 {
        match self {
            ParamValue::Int(i) => i as f64,
            ParamValue::Float(f) => f as f64,
        }
    }
}

/// A ULog file, read.
#[derive(Debug, Clone)]
pub struct ULog<'a> {
    /// The header's file version.
    pub version: u8,
    /// The header's time stamp, µs.
    pub start_us: u64,
    /// The formats, by name.
    pub formats: HashMap<String, std::rc::Rc<Format>>,
    /// The subscriptions in order of appearance, with their data.
    pub topics: Vec<Topic<'a>>,
    /// `I` information: key name → raw value bytes.
    pub info: HashMap<String, Vec<u8>>,
    /// The parameters of the definitions section.
    pub initial_params: HashMap<String, ParamValue>,
    /// Parameters changed in the data section: (the last data time stamp
    /// before it, µs, as pyulog gives it; name; value).
    pub changed_params: Vec<(u64, String, ParamValue)>,
    /// Whether the file ends inside a message.
    pub truncated: bool,
    /// Messages of an unknown type, skipped.
    pub skipped_messages: usize,
}

impl ULog<'_> {
    /// An information string (`char[..]` value), e.g. `ver_sw`, `sys_name`.
    pub fn info_str(&self, key: &str) -> Option<String> {
        self.info.get(key).map(|b| {
            String::from_utf8_lossy(b)
                .trim_end_matches('\0')
                .to_string()
        })
    }

    /// The topic `name` instance `multi_id`.
    pub fn topic(&self, name: &str, multi_id: u8) -> Option<&Topic<'_>> {
        self.topics
            .iter()
            .find(|t| t.name == name && t.multi_id == multi_id)
    }

    /// Every instance of topic `name` with data, by `multi_id`.
    pub fn instances(&self, name: &str) -> Vec<&Topic<'_>> {
        let mut v: Vec<&Topic<'_>> = self
            .topics
            .iter()
            .filter(|t| t.name == name && !t.data.is_empty())
            .collect();
        v.sort_by_key(|t| t.multi_id);
        v
    }

    /// A parameter's initial value.
    pub fn param(&self, name: &str) -> Option<f64> {
        self.initial_params.get(name).map(|v| v.as_f64())
    }
}

/// Raw (unresolved) field of a format definition.
struct RawField {
    ty: String,
    count: Option<usize>,
    name: String,
}

fn parse_format_text(s: &str, offset: usize) -> Result<(String, Vec<RawField>), ULogError> {
    let bad = |reason: String| ULogError::BadFormat { offset, reason };
    let (name, rest) = s
        .split_once(':')
        .ok_or_else(|| bad("no ':' after the name".into()))?;
    let mut fields = Vec::new();
    for f in rest.split(';').filter(|f| !f.is_empty()) {
        let (ty, fname) = f
            .trim()
            .split_once(' ')
            .ok_or_else(|| bad(format!("field '{f}' has no type and name")))?;
        let (ty, count) = match ty.split_once('[') {
            Some((t, n)) => {
                let n: usize = n
                    .strip_suffix(']')
                    .and_then(|n| n.parse().ok())
                    .filter(|&n| n <= 65535)
                    .ok_or_else(|| bad(format!("array type '{ty}' is malformed")))?;
                (t.to_string(), Some(n))
            }
            None => (ty.to_string(), None),
        };
        fields.push(RawField {
            ty,
            count,
            name: fname.to_string(),
        });
    }
    Ok((name.to_string(), fields))
}

/// Flattens `name` into `out` at byte `base`; returns the size.
fn flatten(
    raw: &HashMap<String, (Vec<RawField>, usize)>,
    name: &str,
    prefix: &str,
    base: usize,
    depth: usize,
    out: &mut Vec<Field>,
) -> Result<usize, String> {
    if depth > MAX_NESTING {
        return Err(format!("formats nest deeper than {MAX_NESTING}"));
    }
    let (fields, _) = raw
        .get(name)
        .ok_or_else(|| format!("type '{name}' is not defined"))?;
    let mut off = 0usize;
    for f in fields {
        let n = f.count.unwrap_or(1);
        let padding = f.name.starts_with("_padding");
        for i in 0..n {
            let fname = match f.count {
                Some(_) => format!("{prefix}{}[{i}]", f.name),
                None => format!("{prefix}{}", f.name),
            };
            let size = if let Some(p) = Prim::parse(&f.ty) {
                if !padding {
                    out.push(Field {
                        name: fname,
                        prim: p,
                        offset: base + off,
                    });
                }
                p.size()
            } else {
                flatten(raw, &f.ty, &format!("{fname}."), base + off, depth + 1, out)?
            };
            off = off
                .checked_add(size)
                .filter(|&o| base + o <= 65535)
                .ok_or_else(|| {
                    "a format is larger than a message can be (65 535 bytes)".to_string()
                })?;
            if f.ty == "char" && f.count.is_some() {
                // A string: one field per character is what pyulog gives too.
            }
        }
    }
    Ok(off)
}

fn u16_at(b: &[u8], i: usize) -> Option<u16> {
    Some(u16::from_le_bytes(b.get(i..i + 2)?.try_into().ok()?))
}

/// A key-value (`I`, `P`) body: `key_len`, `"type name"`, value.
fn key_value(b: &[u8]) -> Option<(&str, &str, &[u8])> {
    let n = *b.first()? as usize;
    let key = std::str::from_utf8(b.get(1..1 + n)?).ok()?;
    let (ty, name) = key.split_once(' ')?;
    Some((ty, name, b.get(1 + n..)?))
}

fn param_value(ty: &str, v: &[u8]) -> Option<ParamValue> {
    match ty {
        "int32_t" => Some(ParamValue::Int(i32::from_le_bytes(
            v.get(..4)?.try_into().ok()?,
        ))),
        "float" => Some(ParamValue::Float(f32::from_le_bytes(
            v.get(..4)?.try_into().ok()?,
        ))),
        _ => None,
    }
}

/// Reads the 16-byte header: the file version and the start time, µs.
fn header(data: &[u8]) -> Result<(u8, u64), ULogError> {
    if data.len() < 16 || !data.starts_with(&MAGIC) {
        return Err(ULogError::BadHeader);
    }
    let start_us = u64::from_le_bytes(data[8..16].try_into().map_err(|_| ULogError::BadHeader)?);
    Ok((data[7], start_us))
}

/// Everything of a ULog but the data messages' payloads, built message by
/// message: the one interpretation of the messages behind [`parse`] (bytes
/// in memory) and [`parse_from`] (a stream).
#[derive(Default)]
struct Builder {
    raw: HashMap<String, (Vec<RawField>, usize)>,
    formats: HashMap<String, std::rc::Rc<Format>>,
    /// The subscriptions: name, `multi_id`, format.
    subscriptions: Vec<(String, u8, std::rc::Rc<Format>)>,
    by_id: HashMap<u16, usize>,
    info: HashMap<String, Vec<u8>>,
    initial_params: HashMap<String, ParamValue>,
    changed_params: Vec<(u64, String, ParamValue)>,
    in_data: bool,
    last_ts: u64,
    skipped: usize,
    order: usize,
}

impl Builder {
    /// Takes one message (`kind`, `body`, at byte `offset`); for a data
    /// message of a subscribed topic, returns the topic's index (its
    /// payload is `body[2..]`).
    fn message(
        &mut self,
        kind: u8,
        body: &[u8],
        offset: usize,
    ) -> Result<Option<usize>, ULogError> {
        let short = |len: usize| ULogError::ShortMessage {
            kind: kind as char,
            offset,
            len,
        };
        match kind {
            b'B' => {}
            b'F' => {
                let text = std::str::from_utf8(body).map_err(|_| ULogError::BadFormat {
                    offset,
                    reason: "not UTF-8".into(),
                })?;
                let (name, fields) = parse_format_text(text, offset)?;
                self.order += 1;
                self.raw.insert(name, (fields, self.order));
            }
            b'I' => {
                if let Some((_, name, v)) = key_value(body) {
                    self.info.insert(name.to_string(), v.to_vec());
                }
            }
            b'M' | b'Q' => {}
            b'P' => {
                let (ty, name, v) = key_value(body).ok_or_else(|| short(body.len()))?;
                if let Some(v) = param_value(ty, v) {
                    if self.in_data {
                        self.changed_params
                            .push((self.last_ts, name.to_string(), v));
                    } else {
                        self.initial_params.insert(name.to_string(), v);
                    }
                }
            }
            b'A' => {
                self.in_data = true;
                if body.len() < 3 {
                    return Err(short(body.len()));
                }
                let multi_id = body[0];
                let id = u16_at(body, 1).ok_or_else(|| short(body.len()))?;
                let name = String::from_utf8_lossy(&body[3..]).to_string();
                let format = match self.formats.get(&name) {
                    Some(f) => f.clone(),
                    None => {
                        if !self.raw.contains_key(&name) {
                            return Err(ULogError::UnknownTopic { name, offset });
                        }
                        let mut fields = Vec::new();
                        let size = flatten(&self.raw, &name, "", 0, 0, &mut fields)
                            .map_err(|reason| ULogError::BadFormat { offset, reason })?;
                        let f = std::rc::Rc::new(Format {
                            name: name.clone(),
                            fields,
                            size,
                        });
                        self.formats.insert(name.clone(), f.clone());
                        f
                    }
                };
                self.by_id.insert(id, self.subscriptions.len());
                self.subscriptions.push((name, multi_id, format));
            }
            b'R' => {
                if let Some(id) = u16_at(body, 0) {
                    self.by_id.remove(&id);
                }
            }
            b'D' => {
                let id = u16_at(body, 0).ok_or_else(|| short(body.len()))?;
                if let Some(&t) = self.by_id.get(&id) {
                    let payload = &body[2..];
                    if let Some(ts) = self.subscriptions[t]
                        .2
                        .field("timestamp")
                        .filter(|f| f.offset == 0 && f.prim == Prim::U64)
                        .and_then(|_| payload.get(..8))
                        .and_then(|b| b.try_into().ok())
                        .map(u64::from_le_bytes)
                    {
                        self.last_ts = ts;
                    }
                    return Ok(Some(t));
                }
                self.skipped += 1;
            }
            b'L' | b'C' | b'S' | b'O' => self.in_data = self.in_data || kind != b'S',
            _ => self.skipped += 1,
        }
        Ok(None)
    }

    /// The file read: `data[t]` holds the payloads of subscription `t`
    /// (missing ones are empty).
    fn finish<'a>(
        self,
        version: u8,
        start_us: u64,
        mut data: Vec<Vec<&'a [u8]>>,
        truncated: bool,
    ) -> ULog<'a> {
        data.resize_with(self.subscriptions.len(), Vec::new);
        let topics = self
            .subscriptions
            .into_iter()
            .zip(data)
            .map(|((name, multi_id, format), data)| Topic {
                name,
                multi_id,
                format,
                data,
            })
            .collect();
        ULog {
            version,
            start_us,
            formats: self.formats,
            topics,
            info: self.info,
            initial_params: self.initial_params,
            changed_params: self.changed_params,
            truncated,
            skipped_messages: self.skipped,
        }
    }
}

/// Reads a ULog file held in `data`.
///
/// # Errors
/// [`ULogError`].
pub fn parse(data: &[u8]) -> Result<ULog<'_>, ULogError> {
    let (version, start_us) = header(data)?;
    let mut b = Builder::default();
    let mut payloads: Vec<Vec<&[u8]>> = Vec::new();
    let mut truncated = false;
    let mut pos = 16usize;
    while pos < data.len() {
        let Some(size) = u16_at(data, pos) else {
            truncated = true;
            break;
        };
        let Some(&kind) = data.get(pos + 2) else {
            truncated = true;
            break;
        };
        let body_start = pos + 3;
        let Some(body) = data.get(body_start..body_start + size as usize) else {
            truncated = true;
            break;
        };
        let offset = pos;
        pos = body_start + size as usize;
        if let Some(t) = b.message(kind, body, offset)? {
            if payloads.len() <= t {
                payloads.resize_with(t + 1, Vec::new);
            }
            payloads[t].push(&body[2..]);
        }
    }
    Ok(b.finish(version, start_us, payloads, truncated))
}

/// A ULog read from a stream by [`parse_from`]: the data of the topics it
/// was asked to keep, owned; [`StreamedULog::view`] gives the [`ULog`].
#[derive(Debug, Clone)]
pub struct StreamedULog {
    /// Everything but the data payloads.
    meta: ULog<'static>,
    /// Per subscription: its payloads end to end, and where each ends.
    store: Vec<(Vec<u8>, Vec<usize>)>,
    /// Bytes read from the stream.
    pub bytes: u64,
}

impl StreamedULog {
    /// The file as [`parse`] gives it, but with data only for the topics
    /// kept (the others have none).
    pub fn view(&self) -> ULog<'_> {
        let mut u: ULog<'_> = self.meta.clone();
        for (t, (bytes, ends)) in self.store.iter().enumerate() {
            let mut start = 0;
            u.topics[t].data = ends
                .iter()
                .map(|&end| {
                    let s = &bytes[start..end];
                    start = end;
                    s
                })
                .collect();
        }
        u
    }
}

/// Fills `buf` from `r` as far as the stream goes; returns how many bytes
/// were read (fewer than `buf.len()` only at its end).
fn read_full<R: std::io::Read>(r: &mut R, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Reads a ULog from a stream (a file, a pipe, standard input) without
/// holding it: one message at a time (at most 65 538 bytes), keeping the
/// data payloads only of the topics whose name `keep` accepts. Everything
/// else — formats, subscriptions, information, parameters, the counts —
/// is what [`parse`] gives on the whole file (compared in
/// `crates/magcal-io/tests/px4_logs.rs`), so memory grows with the kept
/// topics, not with the log.
///
/// # Errors
/// The stream's read error (outer), or [`ULogError`] (inner).
pub fn parse_from<R: std::io::Read>(
    mut src: R,
    keep: &dyn Fn(&str) -> bool,
) -> std::io::Result<Result<StreamedULog, ULogError>> {
    let mut head = [0u8; 16];
    let n = read_full(&mut src, &mut head)?;
    let (version, start_us) = match header(&head[..n]) {
        Ok(h) => h,
        Err(e) => return Ok(Err(e)),
    };
    let mut b = Builder::default();
    let mut store: Vec<(Vec<u8>, Vec<usize>)> = Vec::new();
    let mut kept: Vec<bool> = Vec::new();
    let mut body = vec![0u8; usize::from(u16::MAX)];
    let truncated;
    let mut pos = 16usize;
    loop {
        let mut mh = [0u8; 3];
        let got = read_full(&mut src, &mut mh)?;
        if got < 3 {
            truncated = got > 0;
            pos += got;
            break;
        }
        let size = usize::from(u16::from_le_bytes([mh[0], mh[1]]));
        let got = read_full(&mut src, &mut body[..size])?;
        if got < size {
            truncated = true;
            pos += 3 + got;
            break;
        }
        let offset = pos;
        pos += 3 + size;
        let body = &body[..size];
        match b.message(mh[2], body, offset) {
            Ok(Some(t)) => {
                while kept.len() < b.subscriptions.len() {
                    kept.push(keep(&b.subscriptions[kept.len()].0));
                    store.push((Vec::new(), Vec::new()));
                }
                if kept[t] {
                    let (bytes, ends) = &mut store[t];
                    bytes.extend_from_slice(&body[2..]);
                    ends.push(bytes.len());
                }
            }
            Ok(None) => {}
            Err(e) => return Ok(Err(e)),
        }
    }
    Ok(Ok(StreamedULog {
        meta: b.finish(version, start_us, Vec::new(), truncated),
        store,
        bytes: pos as u64,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(kind: u8, body: &[u8]) -> Vec<u8> {
        let mut v = (body.len() as u16).to_le_bytes().to_vec();
        v.push(kind);
        v.extend_from_slice(body);
        v
    }

    fn header() -> Vec<u8> {
        let mut v = MAGIC.to_vec();
        v.push(1);
        v.extend_from_slice(&0u64.to_le_bytes());
        v
    }

    #[test]
    fn nested_arrays_and_padding() {
        let mut f = header();
        f.extend(msg(b'F', b"inner:float a;uint8_t[3] _padding0;"));
        f.extend(msg(b'F', b"t:uint64_t timestamp;inner[2] n;int16_t k;"));
        let mut p = vec![11u8];
        p.extend_from_slice(b"int32_t X_Y");
        p.extend_from_slice(&7i32.to_le_bytes());
        f.extend(msg(b'P', &p));
        let mut a = vec![0u8];
        a.extend_from_slice(&3u16.to_le_bytes()[..]);
        a.extend_from_slice(b"t");
        f.extend(msg(b'A', &a));
        let mut d = 3u16.to_le_bytes().to_vec();
        d.extend_from_slice(&42u64.to_le_bytes());
        d.extend_from_slice(&1.5f32.to_le_bytes());
        d.extend_from_slice(&[0; 3]);
        d.extend_from_slice(&(-2.0f32).to_le_bytes());
        d.extend_from_slice(&[0; 3]);
        d.extend_from_slice(&(-9i16).to_le_bytes());
        f.extend(msg(b'D', &d));
        f.extend(msg(b'P', &p));
        let u = parse(&f).unwrap();
        let t = u.topic("t", 0).unwrap();
        assert_eq!(t.format.size, 8 + 2 * 7 + 2);
        let names: Vec<&str> = t.format.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["timestamp", "n[0].a", "n[1].a", "k"]);
        assert_eq!(t.timestamps().unwrap(), [42]);
        assert_eq!(t.column("n[1].a").unwrap(), [-2.0]);
        assert_eq!(t.column("k").unwrap(), [-9.0]);
        assert_eq!(u.param("X_Y"), Some(7.0));
        assert_eq!(u.changed_params, [(42, "X_Y".into(), ParamValue::Int(7))]);
        assert!(!u.truncated);
        // Cut anywhere: never a panic.
        for n in 0..f.len() {
            let _ = parse(&f[..n]);
        }
    }

    #[test]
    fn hostile_definitions_are_errors() {
        let mut f = header();
        f.extend(msg(b'F', b"a:b x;"));
        f.extend(msg(b'F', b"b:a y;"));
        let mut a = vec![0u8, 1, 0];
        a.extend_from_slice(b"a");
        f.extend(msg(b'A', &a));
        assert!(matches!(parse(&f), Err(ULogError::BadFormat { .. })));
        let mut f = header();
        f.extend(msg(b'F', b"a:uint64_t[65535] x;"));
        let mut a = vec![0u8, 1, 0];
        a.extend_from_slice(b"a");
        f.extend(msg(b'A', &a));
        assert!(matches!(parse(&f), Err(ULogError::BadFormat { .. })));
        assert_eq!(parse(b"ULog").unwrap_err(), ULogError::BadHeader);
    }
}
