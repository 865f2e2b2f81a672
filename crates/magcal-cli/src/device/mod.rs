//! Talking to an ADIS16480 through a Bus Pirate: the library part of
//! `magcal capture`, `magcal write` and `magcal read-registers`, reusable by
//! other front ends (the Python package).
//!
//! - [`bus`] — the [`bus::FrameBus`] trait (one 16-bit frame per
//!   chip-select cycle), a scripted mock and a recording wrapper.
//! - [`buspirate`] — the Bus Pirate's binary SPI mode over a serial port,
//!   with timeouts and resynchronisation.
//! - [`adis16480`] — typed registers, the driver (pipelined reads, byte
//!   writes, pages) and unit conversions.
//! - [`correction`] — the assumed device correction equation and the
//!   register conversion, in one place.
//!
//! The reference is `docs/device.md`.

pub mod adis16480;
pub mod bus;
#[cfg(feature = "device")]
pub mod buspirate;
pub use magcal_io::adis16480::correction;
