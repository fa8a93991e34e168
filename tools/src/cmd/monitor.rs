//! `backdrive monitor`: watch a running bench in the terminal (ratatui, crossterm backend),
//! as plain lines (`--plain`), or as one frame of text (`--snapshot`). The view itself is in
//! [`crate::monitor`]; this is the command's loop.

use crate::exit;
use crate::monitor::{MonitorState, Source, draw, text};
use anyhow::Context;
use backdrive_core::transport::termination_flag;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use std::io::{IsTerminal, Write};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// How often the loop takes what arrived and looks at the keyboard, between redraws. At
/// 10 kHz that is ~100 messages per service per pass, far below the 2048 a queue holds.
const PASS: Duration = Duration::from_millis(10);

/// Arguments of `backdrive monitor`.
#[derive(Debug, clap::Args)]
pub struct MonitorArgs {
    /// Instance of the running bench (printed by `backdrive run`).
    #[arg(long, env = "BACKDRIVE_INSTANCE")]
    pub instance: String,
    /// Redraw and ask the bench's status every this many milliseconds.
    #[arg(long, default_value_t = 100)]
    pub refresh_ms: u64,
    /// Plant time the plots and the percentiles cover [s].
    #[arg(long, default_value_t = 2.0)]
    pub window_s: f64,
    /// Exit when the bench ends (default: say so and stay until quit).
    #[arg(long)]
    pub exit_on_end: bool,
    /// The joint whose Δθ and ω_L are plotted at start (0 to the joint count − 1; in the
    /// terminal view the digit keys and Tab change it; `--plain` prints every joint).
    #[arg(long, default_value_t = 0)]
    pub joint: usize,
    /// No terminal view: one plain line per refresh and one per event (for pipes and logs).
    #[arg(long, conflicts_with = "snapshot")]
    pub plain: bool,
    /// Watch for one window (--window-s of wall time, or until the bench ends), then print
    /// one frame of WIDTHxHEIGHT cells as text and exit.
    #[arg(long, value_name = "WIDTHxHEIGHT", num_args = 0..=1, default_missing_value = "120x40")]
    pub snapshot: Option<String>,
}

/// Runs `backdrive monitor`; exit code [`exit::OK`] when quit or the bench ended.
pub fn run(a: MonitorArgs) -> anyhow::Result<i32> {
    anyhow::ensure!(
        a.refresh_ms >= 10,
        "--refresh-ms {}: must be at least 10",
        a.refresh_ms
    );
    anyhow::ensure!(
        a.window_s.is_finite() && a.window_s > 0.0 && a.window_s <= 3600.0,
        "--window-s {}: must be in (0, 3600]",
        a.window_s
    );
    let size = a.snapshot.as_deref().map(parse_size).transpose()?;
    if !a.plain && size.is_none() && !std::io::stdout().is_terminal() {
        anyhow::bail!(
            "stdout is not a terminal: `backdrive monitor` draws a terminal view; use --plain for one line per refresh, or --snapshot for one frame as text"
        );
    }
    let (source, status) = Source::connect(&a.instance)?;
    let mut m = Monitor {
        state: MonitorState::new(&a.instance, a.window_s, status.rate_hz),
        source,
        refresh: Duration::from_millis(a.refresh_ms),
        next_status: Instant::now(),
    };
    m.state.on_status(status);
    anyhow::ensure!(
        m.state.select_joint(a.joint),
        "--joint {}: bench `{}` has {} joint(s) (0 to {})",
        a.joint,
        a.instance,
        m.state.joints,
        m.state.joints.saturating_sub(1)
    );
    m.source.refresh_listing(&mut m.state);
    match size {
        Some((w, h)) => m.snapshot(a.window_s, w, h),
        None if a.plain => m.plain(a.exit_on_end),
        None => m.terminal(a.exit_on_end),
    }
}

/// `WIDTHxHEIGHT`, each 20..=1000 cells.
fn parse_size(s: &str) -> anyhow::Result<(u16, u16)> {
    let bad = || anyhow::anyhow!("--snapshot `{s}`: expected WIDTHxHEIGHT, e.g. 120x40");
    let (w, h) = s.split_once('x').ok_or_else(bad)?;
    let (w, h): (u16, u16) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    anyhow::ensure!(
        (20..=1000).contains(&w) && (20..=1000).contains(&h),
        "--snapshot `{s}`: width and height must be 20 to 1000 cells"
    );
    Ok((w, h))
}

struct Monitor {
    state: MonitorState,
    source: Source,
    refresh: Duration,
    next_status: Instant,
}

impl Monitor {
    /// Takes what arrived; asks the status when a refresh is due (not once the bench
    /// ended). True when a refresh was due.
    fn pass(&mut self) -> bool {
        self.source.drain(&mut self.state);
        let now = Instant::now();
        if now < self.next_status {
            return false;
        }
        if self.state.ended.is_none() {
            self.source.refresh_status(&mut self.state);
        }
        self.next_status = now + self.refresh;
        true
    }

    fn snapshot(mut self, window_s: f64, w: u16, h: u16) -> anyhow::Result<i32> {
        let until = Instant::now() + Duration::from_secs_f64(window_s);
        while Instant::now() < until && self.state.ended.is_none() {
            self.pass();
            std::thread::sleep(PASS);
        }
        self.source.drain(&mut self.state);
        if self.state.ended.is_none() {
            self.source.refresh_status(&mut self.state);
        }
        print!("{}", text::snapshot(&self.state, w, h));
        Ok(exit::OK)
    }

    fn plain(mut self, exit_on_end: bool) -> anyhow::Result<i32> {
        let stop = termination_flag();
        let mut out = std::io::stdout().lock();
        let (mut printed, mut said_end) = (0, false);
        while !stop.load(Ordering::Relaxed) {
            let due = self.pass();
            let seen = printed;
            for e in self.state.events().filter(|e| e.seq > seen) {
                writeln!(out, "{}", text::event_line(e))?;
                printed = e.seq;
            }
            if due && !said_end {
                writeln!(out, "{}", text::line(&self.state))?;
            }
            if let (Some(why), false) = (&self.state.ended, said_end) {
                writeln!(out, "bench ended: {why}")?;
                said_end = true;
            }
            out.flush()?;
            if said_end && exit_on_end {
                break;
            }
            std::thread::sleep(PASS);
        }
        Ok(exit::OK)
    }

    fn terminal(mut self, exit_on_end: bool) -> anyhow::Result<i32> {
        let stop = termination_flag();
        let mut term = TerminalGuard::new()?;
        let mut redraw = true;
        while !stop.load(Ordering::Relaxed) {
            redraw |= self.pass();
            if redraw {
                term.0.draw(|f| draw(f, &self.state))?;
                redraw = false;
            }
            if self.state.ended.is_some() && exit_on_end {
                break;
            }
            if event::poll(PASS)? {
                match event::read()? {
                    Event::Key(k)
                        if k.kind == KeyEventKind::Press && quits(k.code, k.modifiers) =>
                    {
                        break;
                    }
                    Event::Key(k) if k.kind == KeyEventKind::Press => {
                        redraw |= select(&mut self.state, k.code);
                    }
                    Event::Resize(..) => redraw = true,
                    _ => {}
                }
            }
        }
        drop(term);
        if let Some(why) = &self.state.ended {
            println!("backdrive monitor: bench ended: {why}");
        }
        Ok(exit::OK)
    }
}

/// The joint keys: a digit shows that joint (if the bench has it), Tab the next one; true
/// if the key was one of them.
fn select(state: &mut crate::monitor::MonitorState, code: KeyCode) -> bool {
    match code {
        KeyCode::Char(c @ '0'..='9') => state.select_joint(c as usize - '0' as usize),
        KeyCode::Tab => {
            state.next_joint();
            true
        }
        _ => false,
    }
}

/// `q`, Esc and Ctrl-C quit (in raw mode Ctrl-C is a key, not a signal).
fn quits(code: KeyCode, mods: KeyModifiers) -> bool {
    matches!(code, KeyCode::Char('q') | KeyCode::Esc)
        || (code == KeyCode::Char('c') && mods.contains(KeyModifiers::CONTROL))
}

/// The terminal in raw mode on the alternate screen, restored when dropped (on an error
/// too); ratatui's panic hook restores it on a panic.
struct TerminalGuard(ratatui::DefaultTerminal);

impl TerminalGuard {
    fn new() -> anyhow::Result<Self> {
        ratatui::try_init()
            .map(Self)
            .context("cannot put the terminal into raw mode")
    }
}

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        ratatui::restore();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_quit_keys() {
        assert_eq!(parse_size("120x40").unwrap(), (120, 40));
        assert!(parse_size("120").is_err());
        assert!(parse_size("5x40").is_err());
        assert!(quits(KeyCode::Char('q'), KeyModifiers::NONE));
        assert!(quits(KeyCode::Esc, KeyModifiers::NONE));
        assert!(quits(KeyCode::Char('c'), KeyModifiers::CONTROL));
        assert!(!quits(KeyCode::Char('c'), KeyModifiers::NONE));
    }

    #[test]
    fn joint_keys_select_only_joints_the_bench_has() {
        let mut s = MonitorState::new("k", 1.0, 1000.0);
        s.joints = 3;
        assert!(select(&mut s, KeyCode::Char('2')));
        assert_eq!(s.joint, 2);
        assert!(!select(&mut s, KeyCode::Char('3')));
        assert_eq!(s.joint, 2);
        assert!(select(&mut s, KeyCode::Tab));
        assert_eq!(s.joint, 0, "Tab after the last joint wraps to joint 0");
        assert!(!select(&mut s, KeyCode::Char('x')));
    }
}
