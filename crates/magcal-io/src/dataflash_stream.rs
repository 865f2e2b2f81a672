//! Reading a DataFlash log from a stream (a file, a pipe, standard input)
//! without holding it in memory.
//!
//! [`StreamParser`] yields exactly the messages, in the same order, with
//! the same byte offsets and the same [`ParseStats`], as the in-memory
//! [`Parser`](crate::dataflash::Parser) does on the whole log (compared
//! message by message in `crates/magcal-io/tests/dataflash_stream.rs`,
//! with buffers down to one byte): bytes that do not start a message of a
//! known type are skipped one at a time, a message cut by the end of the
//! stream is counted as truncated, a malformed `FMT` stops it with
//! [`DataFlashError::BadFormat`].
//!
//! It holds one buffer of at least [`MIN_BUFFER`] bytes (a message is at
//! most 255 bytes long), refilled from the stream as the messages are
//! consumed: its memory does not grow with the log. A read error of the
//! stream ends the messages; [`StreamParser::take_io_error`] returns it.

use std::io::{self, Read};
use std::sync::Arc;

use crate::dataflash::{DataFlashError, Decoder, Format, Message, ParseStats, is_dataflash};

/// The default buffer size, bytes.
pub const DEFAULT_BUFFER: usize = 1 << 16;
/// The smallest buffer: the longest message (a length byte: 255).
pub const MIN_BUFFER: usize = 256;

/// Walks the messages of a DataFlash log read from `R`.
#[derive(Debug)]
pub struct StreamParser<R> {
    src: R,
    buf: Vec<u8>,
    /// Bytes of `buf` in use.
    len: usize,
    /// Index in `buf` of the next byte to parse.
    at: usize,
    /// Absolute offset of `buf[0]` in the log.
    base: usize,
    /// How many bytes one read asks for at most (tests use tiny reads).
    read_size: usize,
    eof: bool,
    io_error: Option<io::Error>,
    decoder: Decoder,
    checked: bool,
}

impl<R: Read> StreamParser<R> {
    /// A parser of the stream `src` with a [`DEFAULT_BUFFER`] buffer.
    pub fn new(src: R) -> Self {
        Self::with_buffer(src, DEFAULT_BUFFER, DEFAULT_BUFFER)
    }

    /// A parser with a buffer of `buffer` bytes (at least [`MIN_BUFFER`])
    /// that reads at most `read_size` bytes (at least 1) at a time.
    pub fn with_buffer(src: R, buffer: usize, read_size: usize) -> Self {
        StreamParser {
            src,
            buf: vec![0; buffer.max(MIN_BUFFER)],
            len: 0,
            at: 0,
            base: 0,
            read_size: read_size.max(1),
            eof: false,
            io_error: None,
            decoder: Decoder::new(),
            checked: false,
        }
    }

    /// What was skipped so far.
    pub fn stats(&self) -> ParseStats {
        self.decoder.stats
    }

    /// The format of message `name`, if an `FMT` defined it so far.
    pub fn format(&self, name: &str) -> Option<&Arc<Format>> {
        self.decoder.format(name)
    }

    /// The stream's read error that ended the messages, if one did.
    pub fn take_io_error(&mut self) -> Option<io::Error> {
        self.io_error.take()
    }

    /// Makes at least `n` bytes available from `at` (fewer only at the end
    /// of the stream or after a read error); returns how many are.
    fn fill(&mut self, n: usize) -> usize {
        while self.len - self.at < n && !self.eof {
            if self.len == self.buf.len() {
                // Move the unparsed tail to the front.
                self.buf.copy_within(self.at..self.len, 0);
                self.base += self.at;
                self.len -= self.at;
                self.at = 0;
            }
            let end = self.buf.len().min(self.len + self.read_size);
            match self.src.read(&mut self.buf[self.len..end]) {
                Ok(0) => self.eof = true,
                Ok(k) => self.len += k,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    self.io_error = Some(e);
                    self.eof = true;
                }
            }
        }
        self.len - self.at
    }

    /// The next message, `None` at the end (of the stream, or after an
    /// error).
    ///
    /// # Errors
    /// [`DataFlashError::NotDataFlash`] when the stream does not start with
    /// an `FMT` message; a malformed `FMT`
    /// ([`DataFlashError::BadFormat`]). The parser stops after either.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Option<Result<Message<'_>, DataFlashError>> {
        if self.decoder.failed {
            return None;
        }
        if !self.checked {
            self.checked = true;
            let n = self.fill(3);
            if !is_dataflash(&self.buf[self.at..self.at + n]) {
                self.decoder.failed = true;
                if self.io_error.is_some() {
                    return None;
                }
                return Some(Err(DataFlashError::NotDataFlash));
            }
        }
        loop {
            let avail = self.fill(3);
            if avail < 3 {
                if avail > 0 {
                    self.decoder.stats.truncated = true;
                    self.at = self.len;
                }
                return None;
            }
            let p = self.at;
            let Some(fmt) = self.decoder.lookup(&self.buf[p..p + 3]) else {
                self.at += 1;
                continue;
            };
            if self.fill(fmt.length) < fmt.length {
                self.decoder.stats.truncated = true;
                self.at = self.len;
                return None;
            }
            // `fill` may have moved the bytes: the message starts at `at`.
            let p = self.at;
            let offset = self.base + p;
            self.at += fmt.length;
            let body = &self.buf[p + 3..p + fmt.length];
            if let Err(e) = self.decoder.accept(&fmt, offset, body) {
                return Some(Err(e));
            }
            return Some(Ok(Message {
                body,
                format: fmt,
                offset,
            }));
        }
    }
}
