//! The live guide of `magcal capture`, drawn with ratatui's `TestBackend`
//! at scripted frames of the emulator's scenario (the samples the emulated
//! ADIS16480 outputs, through the same register words and conversions as a
//! capture), compared with the committed snapshots in
//! `tests/snapshots/`. `MAGCAL_BLESS=1` rewrites them; look at the diff.

use std::path::PathBuf;

use magcal_cli::device::adis16480::SampleWords;
use magcal_cli::emulator::Scenario;
use magcal_cli::guide::{Coverage, TurnTracker};
use magcal_cli::guide_tui::{HEIGHT, buffer_lines, render};
use magcal_cli::guide_view::{GuideStats, Plan, Snapshot, View};
use magcal_core::Method;
use ratatui::Terminal;
use ratatui::backend::TestBackend;

const RATE: f64 = 500.0;
const WIDTH: u16 = 110;

/// The guide's view after the first `n` samples of the emulator's
/// scenario (seed 2026, the default of `magcal emulate`).
fn view_after(n: u64, method: Method) -> View {
    let scenario = Scenario::new(2026, RATE, None, None).unwrap();
    let mut tracker = TurnTracker::new();
    let mut coverage = Coverage::new();
    let mut stats = GuideStats::new();
    for k in 0..n {
        let s = scenario.sample(k);
        let w = SampleWords::from_physical(s.mag_gauss, s.accel_g, s.gyro_rad_s, k as u16);
        let (m, a, g) = (w.mag_to_gauss(), w.accel_to_g(), w.gyro_to_rad_per_s());
        tracker.push(k as f64 / RATE, Some(a), Some(g));
        coverage.push(m);
        stats.push(m, Some(a), Some(g), false);
    }
    View::new(&Snapshot {
        plan: Plan::new(method, true),
        tracker: &tracker,
        coverage: &coverage,
        stats: &stats,
        records: n,
        elapsed_s: n as f64 / RATE,
        rate_hz: RATE,
        resyncs: 0,
    })
}

fn draw(view: &View) -> String {
    let mut term = Terminal::new(TestBackend::new(WIDTH, HEIGHT)).unwrap();
    term.draw(|f| render(view, f.area(), f.buffer_mut()))
        .unwrap();
    let mut s = buffer_lines(term.backend().buffer()).join("\n");
    s.push('\n');
    s
}

fn check(name: &str, got: &str) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/snapshots")
        .join(format!("{name}.txt"));
    if std::env::var_os("MAGCAL_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&path)
        .unwrap_or_else(|_| panic!("{} missing: run with MAGCAL_BLESS=1", path.display()));
    assert_eq!(
        got,
        want,
        "{name}: the frame changed (MAGCAL_BLESS=1 rewrites {})",
        path.display()
    );
}

#[test]
fn paper_mid_first_turn() {
    let v = view_after(360, Method::Paper);
    let s = draw(&v);
    assert!(s.contains("turn 1 of 3: hold body z vertical"), "{s}");
    assert!(s.contains("level enough"), "{s}");
    check("guide_paper_0360", &s);
}

#[test]
fn paper_second_turn() {
    let v = view_after(1080, Method::Paper);
    let s = draw(&v);
    assert!(s.contains("turn 2 of 3: hold body y vertical"), "{s}");
    assert!(s.contains("turns: z ✓ y · x ·"), "{s}");
    check("guide_paper_1080", &s);
}

#[test]
fn paper_all_turns_done() {
    let v = view_after(2160, Method::Paper);
    let s = draw(&v);
    assert!(s.contains("all three turns are complete"), "{s}");
    assert!(s.contains("turns: z ✓ y ✓ x ✓"), "{s}");
    check("guide_paper_2160", &s);
}

#[test]
fn auto_runs_accel_and_asks_for_no_turns() {
    let v = view_after(360, Method::Auto);
    let s = draw(&v);
    assert!(s.contains("method auto → accel"), "{s}");
    assert!(s.contains("no vertical turns needed"), "{s}");
    assert!(s.contains("any tilt is fine"), "{s}");
    assert!(!s.contains("turn x;"), "{s}");
    check("guide_auto_0360", &s);
    let s = draw(&view_after(2160, Method::Auto));
    check("guide_auto_2160", &s);
}
