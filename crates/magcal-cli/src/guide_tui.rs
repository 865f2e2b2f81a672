//! Drawing the live guide of `magcal capture` ([`crate::guide_view::View`]).
//!
//! The frame is laid out with ratatui's widgets into a [`Buffer`]
//! ([`render`]); the tests draw the same function through ratatui's
//! `TestBackend` and compare with committed snapshots. On a terminal,
//! [`LiveDisplay`] writes the frame's text to stderr below what was printed
//! before and redraws it in place (cursor up, clear line: no alternate
//! screen, no raw mode, no terminal query that could hang), so the last
//! frame stays in the scrollback above the summary. When stderr is not a
//! terminal it falls back to one plain line per [`PLAIN_INTERVAL`].

use std::io::{self, Write};
use std::time::{Duration, Instant};

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Paragraph, Widget};

use crate::guide_view::View;

/// Rows of the frame.
pub const HEIGHT: u16 = 17;
/// Columns used when the terminal's width is unknown; the frame never
/// uses more than [`MAX_WIDTH`].
pub const DEFAULT_WIDTH: u16 = 100;
/// The widest frame drawn.
pub const MAX_WIDTH: u16 = 120;
/// The narrowest terminal the frame is drawn on; below it, plain lines.
pub const MIN_WIDTH: u16 = 60;
/// How often the plain fallback prints a line.
pub const PLAIN_INTERVAL: Duration = Duration::from_secs(2);

/// A text progress bar of `width` cells for `fraction` (0 to 1).
///
/// # Examples
/// ```
/// assert_eq!(magcal_cli::guide_tui::bar(0.5, 10), "[█████░░░░░]");
/// ```
pub fn bar(fraction: f64, width: usize) -> String {
    let f = if fraction.is_finite() {
        fraction.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let full = (f * width as f64).round() as usize;
    format!("[{}{}]", "█".repeat(full), "░".repeat(width - full))
}

/// The lines inside the frame's border.
pub fn lines(view: &View) -> Vec<String> {
    let mut out = vec![format!("step: {}", view.step), view.turn_line()];
    let progress = view
        .turn
        .as_ref()
        .and_then(|t| t.angle_deg)
        .map_or(0.0, |a| a / 360.0);
    out.push(format!(
        "this turn {} {:3.0}%",
        bar(progress, 36),
        100.0 * progress.min(1.0)
    ));
    out.push(view.tilt_line());
    out.push(view.rate_line());
    let rows = view.map_rows();
    let n = rows.len();
    for (k, row) in rows.into_iter().enumerate() {
        let label = match k {
            0 => "+z ",
            _ if k + 1 == n => "-z ",
            _ => "   ",
        };
        let side = match k {
            0 => "directions of the field seen (# = hit; bands +z to -z, 30° sectors from -180°)"
                .to_string(),
            2 => format!(
                "coverage {:.0}% of 96 equal-area bins",
                100.0 * view.coverage
            ),
            _ => String::new(),
        };
        out.push(format!("{label}{row}   {side}"));
    }
    out.push(view.missing_line());
    out.push(view.directions_line());
    out
}

/// Draws the frame into `area` of `buf`.
pub fn render(view: &View, area: Rect, buf: &mut Buffer) {
    let title = format!(" magcal capture — method {} ", view.plan.describe());
    let block = Block::default().borders(Borders::ALL).title(title);
    let text: Vec<Line<'_>> = lines(view).into_iter().map(Line::from).collect();
    Paragraph::new(text).block(block).render(area, buf);
}

/// The text of a buffer, one string per row, trailing spaces removed.
pub fn buffer_lines(buf: &Buffer) -> Vec<String> {
    let area = buf.area;
    (area.top()..area.bottom())
        .map(|y| {
            let mut row = String::new();
            for x in area.left()..area.right() {
                row.push_str(buf.cell((x, y)).map_or(" ", |c| c.symbol()));
            }
            row.trim_end().to_string()
        })
        .collect()
}

/// The frame's text at `width` columns.
pub fn frame_text(view: &View, width: u16) -> Vec<String> {
    let area = Rect::new(0, 0, width, HEIGHT);
    let mut buf = Buffer::empty(area);
    render(view, area, &mut buf);
    buffer_lines(&buf)
}

#[derive(Debug)]
enum Mode {
    Off,
    Terminal { width: u16, drawn: bool },
    Plain { last: Option<Instant> },
}

/// The live display on stderr: a frame redrawn in place on a terminal,
/// plain lines otherwise, nothing with `--quiet`.
#[derive(Debug)]
pub struct LiveDisplay {
    mode: Mode,
}

impl LiveDisplay {
    /// The display for this process's stderr.
    pub fn new(quiet: bool) -> Self {
        let term = console::Term::stderr();
        let mode = if quiet {
            Mode::Off
        } else if term.is_term() {
            let width = term
                .size_checked()
                .map_or(DEFAULT_WIDTH, |(_, cols)| cols)
                .min(MAX_WIDTH);
            if width >= MIN_WIDTH {
                Mode::Terminal {
                    width,
                    drawn: false,
                }
            } else {
                Mode::Plain { last: None }
            }
        } else {
            Mode::Plain { last: None }
        };
        LiveDisplay { mode }
    }

    /// Whether anything is shown.
    pub fn is_on(&self) -> bool {
        !matches!(self.mode, Mode::Off)
    }

    fn erase(&mut self, e: &mut impl Write) {
        if let Mode::Terminal { drawn, .. } = &mut self.mode
            && *drawn
        {
            let _ = write!(e, "\x1b[{HEIGHT}A\r\x1b[J");
            *drawn = false;
        }
    }

    /// A message above the frame.
    pub fn note(&mut self, msg: &str) {
        if !self.is_on() {
            return;
        }
        let mut e = io::stderr().lock();
        self.erase(&mut e);
        let _ = writeln!(e, "{msg}");
        let _ = e.flush();
    }

    /// Shows a new snapshot.
    pub fn update(&mut self, view: &View) {
        match &mut self.mode {
            Mode::Off => {}
            Mode::Terminal { width, drawn } => {
                let text = frame_text(view, *width);
                let mut e = io::stderr().lock();
                let mut out = String::new();
                if *drawn {
                    out.push_str(&format!("\x1b[{HEIGHT}A"));
                }
                for l in &text {
                    out.push_str("\r\x1b[2K");
                    out.push_str(l);
                    out.push('\n');
                }
                let _ = e.write_all(out.as_bytes());
                let _ = e.flush();
                *drawn = true;
            }
            Mode::Plain { last } => {
                if last.is_none_or(|t| t.elapsed() >= PLAIN_INTERVAL) {
                    *last = Some(Instant::now());
                    eprintln!("{}", view.plain_line());
                }
            }
        }
    }

    /// The last snapshot, shown whatever the interval (the frame stays on
    /// the screen).
    pub fn finish(&mut self, view: &View) {
        if let Mode::Plain { last } = &mut self.mode {
            *last = None;
        }
        self.update(view);
    }
}
