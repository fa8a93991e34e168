//! The per-cycle trace: its row, its CSV form, and the writer that streams rows to a file
//! while the driver loop runs, so a run of any length holds only a bounded queue of rows.
//!
//! The simulator's driver loop is the real-time thread (in real-time mode it ticks on the wall
//! clock), so it never writes files itself: [`TraceWriter::push`] hands each finished row to a
//! writer thread through a lock-free bounded queue (no allocation, no lock, no syscall). When
//! the queue is full, a lockstep run waits for the writer (lockstep has no deadline and its
//! trace must be complete); a real-time run counts the row as lost rather than miss its
//! period, and [`TraceWriter::finish`] reports the loss as an error.
//!
//! Several axes: one line per cycle, axis 0's columns as with one axis (unsuffixed), then each
//! further axis j's columns but `t` with the suffix `_j` (`theta_m_1`, …, `omega_model_1`,
//! [`d_hat_1`, `omega_l_ref_1`], `theta_m_2`, …), see [`trace_header`]. A one-axis trace keeps
//! exactly its columns.

use crossbeam_queue::ArrayQueue;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// Columns of the per-cycle trace, in SI units.
pub const TRACE_COLUMNS: &str =
    "t,theta_m,theta_l,omega_m,omega_l,dtheta,torque_ref,torque_motor,shaft_torque,d_l,omega_model";

/// Rows the writer may fall behind by: 6.5 s at 10 kHz, ≈ 6.8 MB.
pub const QUEUE_ROWS: usize = 1 << 16;

/// One control cycle: true states at the sample instant and the command computed from it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TraceRow {
    /// t_k [s].
    pub t: f64,
    /// θ_M [rad].
    pub theta_m: f64,
    /// θ_L [rad].
    pub theta_l: f64,
    /// ω_M [rad/s].
    pub omega_m: f64,
    /// ω_L [rad/s].
    pub omega_l: f64,
    /// Δθ [rad].
    pub dtheta: f64,
    /// T_M* of this cycle [Nm].
    pub torque_ref: f64,
    /// T_M [Nm].
    pub torque_motor: f64,
    /// T_s [Nm].
    pub shaft_torque: f64,
    /// d_L [Nm].
    pub d_l: f64,
    /// Model response ω [rad/s].
    pub omega_model: f64,
    /// Controller's d̂_L (NaN if none).
    pub d_hat: f64,
    /// Controller's ω_L* (NaN if none).
    pub omega_l_ref: f64,
}

/// The header line (without the newline) of a trace of `joints` axes: [`TRACE_COLUMNS`]
/// (plus `d_hat,omega_l_ref` when `extended`), then each further axis j's columns but `t`
/// suffixed `_j`.
pub fn trace_header(extended: bool, joints: usize) -> String {
    let mut axis0 = TRACE_COLUMNS.to_string();
    if extended {
        axis0.push_str(",d_hat,omega_l_ref");
    }
    let mut h = axis0.clone();
    for j in 1..joints {
        for c in axis0.split(',').skip(1) {
            h.push_str(&format!(",{c}_{j}"));
        }
    }
    h
}

fn write_header(w: &mut impl Write, extended: bool, joints: usize) -> std::io::Result<()> {
    writeln!(w, "{}", trace_header(extended, joints))
}

/// Axis `j`'s part of a line: with `t` for axis 0, after a comma without it for the others.
fn write_axis(w: &mut impl Write, r: &TraceRow, extended: bool, j: usize) -> std::io::Result<()> {
    if j == 0 {
        write!(w, "{}", r.t)?;
    }
    // `{:e}`-free shortest round-trip formatting keeps the CSV exact.
    write!(
        w,
        ",{},{},{},{},{},{},{},{},{},{}",
        r.theta_m,
        r.theta_l,
        r.omega_m,
        r.omega_l,
        r.dtheta,
        r.torque_ref,
        r.torque_motor,
        r.shaft_torque,
        r.d_l,
        r.omega_model
    )?;
    if extended {
        write!(w, ",{},{}", r.d_hat, r.omega_l_ref)?;
    }
    Ok(())
}

/// Writes `rows` as CSV with [`TRACE_COLUMNS`] (plus `d_hat,omega_l_ref` when `extended`).
pub fn write_trace(path: &Path, rows: &[TraceRow], extended: bool) -> std::io::Result<()> {
    write_trace_axes(path, rows, 1, extended)
}

/// Writes the rows of a bench of `joints` axes, `joints` consecutive rows per cycle (axis 0
/// first), as CSV with the columns of [`trace_header`].
pub fn write_trace_axes(
    path: &Path,
    rows: &[TraceRow],
    joints: usize,
    extended: bool,
) -> std::io::Result<()> {
    let joints = joints.max(1);
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    write_header(&mut w, extended, joints)?;
    for frame in rows.chunks(joints) {
        for (j, r) in frame.iter().enumerate() {
            write_axis(&mut w, r, extended, j)?;
        }
        writeln!(w)?;
    }
    w.flush()
}

/// State shared by the loop and the writer thread.
struct Shared {
    queue: ArrayQueue<TraceRow>,
    /// Set by the loop after its last push.
    done: AtomicBool,
    /// Set by the writer when it stopped on an IO error (then nobody drains the queue).
    failed: AtomicBool,
}

/// Streams trace rows to a CSV file from a writer thread (see the module doc).
pub struct TraceWriter {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<std::io::Result<()>>>,
    path: PathBuf,
    wait_when_full: bool,
    joints: usize,
    lost: u64,
}

/// How a streamed trace failed.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The file could not be created or written.
    #[error("cannot write trace {path}: {source}")]
    Io {
        /// Trace file.
        path: PathBuf,
        /// The IO error.
        source: std::io::Error,
    },
    /// The writer fell behind a real-time run by more than [`QUEUE_ROWS`] rows.
    #[error("trace {path} misses {lost} rows: the writer fell {QUEUE_ROWS} rows behind the loop")]
    Lost {
        /// Trace file.
        path: PathBuf,
        /// Rows not written.
        lost: u64,
    },
}

impl TraceWriter {
    /// Creates `path`, writes the header and starts the writer thread. `wait_when_full`: block
    /// the loop when the queue is full (lockstep) instead of dropping the row (real time).
    pub fn create(path: &Path, extended: bool, wait_when_full: bool) -> Result<Self, TraceError> {
        Self::create_axes(path, extended, 1, wait_when_full)
    }

    /// [`TraceWriter::create`] for a bench of `joints` axes: each cycle is one frame of
    /// `joints` rows ([`TraceWriter::push_frame`]), written as one line.
    pub fn create_axes(
        path: &Path,
        extended: bool,
        joints: usize,
        wait_when_full: bool,
    ) -> Result<Self, TraceError> {
        let io = |source| TraceError::Io {
            path: path.to_path_buf(),
            source,
        };
        let joints = joints.max(1);
        let mut w = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
        write_header(&mut w, extended, joints).map_err(io)?;
        let shared = Arc::new(Shared {
            queue: ArrayQueue::new(QUEUE_ROWS),
            done: AtomicBool::new(false),
            failed: AtomicBool::new(false),
        });
        let s = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("trace-writer".into())
            .spawn(move || {
                let r = drain(&s, &mut w, extended, joints).and_then(|()| w.flush());
                if r.is_err() {
                    s.failed.store(true, Ordering::Release);
                }
                r
            })
            .map_err(io)?;
        Ok(Self {
            shared,
            thread: Some(thread),
            path: path.to_path_buf(),
            wait_when_full,
            joints,
            lost: 0,
        })
    }

    /// Queues one cycle's rows, one per axis (as many as the writer was created for). A
    /// real-time run queues all or none of them (a lost cycle never shifts the columns).
    pub fn push_frame(&mut self, rows: &[TraceRow]) {
        let q = &self.shared.queue;
        if !self.wait_when_full && q.capacity() - q.len() < rows.len() {
            // Only this thread pushes, so the room seen here can only grow.
            self.lost += rows.len() as u64;
            return;
        }
        for r in rows.iter().take(self.joints) {
            self.push(*r);
        }
    }

    /// Queues one finished row. Real-time safe: a lock-free push; only a lockstep run whose
    /// queue is full yields to the writer until there is room.
    pub fn push(&mut self, row: TraceRow) {
        let mut row = row;
        loop {
            match self.shared.queue.push(row) {
                Ok(()) => return,
                Err(back) if self.wait_when_full && !self.shared.failed.load(Ordering::Acquire) => {
                    row = back;
                    std::thread::yield_now();
                }
                Err(_) => {
                    self.lost += 1;
                    return;
                }
            }
        }
    }

    /// Lets the writer write what is queued, waits for it and reports how the trace ended.
    pub fn finish(mut self) -> Result<(), TraceError> {
        self.shared.done.store(true, Ordering::Release);
        let joined = self.thread.take().map(|t| t.join());
        let io = match joined {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(std::io::Error::other("the trace writer thread panicked")),
            None => Ok(()),
        };
        io.map_err(|source| TraceError::Io {
            path: self.path.clone(),
            source,
        })?;
        match self.lost {
            0 => Ok(()),
            lost => Err(TraceError::Lost {
                path: self.path.clone(),
                lost,
            }),
        }
    }
}

impl Drop for TraceWriter {
    /// A writer dropped without [`TraceWriter::finish`] (an early error) still ends its thread.
    fn drop(&mut self) {
        self.shared.done.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The writer thread: writes rows as they come until the loop is done and the queue empty.
fn drain(s: &Shared, w: &mut impl Write, extended: bool, joints: usize) -> std::io::Result<()> {
    // The axis the next row belongs to: rows arrive frame by frame, axis 0 first.
    let mut j = 0;
    loop {
        // Read `done` before popping: once it is set, every row is already queued.
        let done = s.done.load(Ordering::Acquire);
        let mut wrote = false;
        while let Some(r) = s.queue.pop() {
            write_axis(w, &r, extended, j)?;
            j = (j + 1) % joints;
            if j == 0 {
                writeln!(w)?;
            }
            wrote = true;
        }
        if done {
            return Ok(());
        }
        if !wrote {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(k: u64) -> TraceRow {
        TraceRow {
            t: k as f64 * 1e-4,
            theta_m: k as f64 / 3.0,
            d_hat: k as f64,
            ..TraceRow::default()
        }
    }

    /// Streaming many more rows than the queue holds gives the same bytes as writing them at
    /// once, because a lockstep writer waits instead of dropping.
    #[test]
    fn streamed_trace_equals_the_trace_written_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let rows: Vec<TraceRow> = (0..3 * QUEUE_ROWS as u64 + 7).map(row).collect();
        let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
        write_trace(&a, &rows, true).unwrap();
        let mut w = TraceWriter::create(&b, true, true).unwrap();
        for r in &rows {
            w.push(*r);
        }
        w.finish().unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    }

    /// Three axes: one line per cycle, axis 0 unsuffixed, the others suffixed, each axis's
    /// values where its header says; a one-axis header is exactly the one-axis columns.
    #[test]
    fn frames_of_several_axes_are_one_line_with_suffixed_columns() {
        assert_eq!(trace_header(false, 1), TRACE_COLUMNS);
        let h = trace_header(true, 3);
        let cols: Vec<&str> = h.split(',').collect();
        assert_eq!(cols.len(), 1 + 3 * 12);
        assert_eq!(&cols[..2], ["t", "theta_m"]);
        assert_eq!(cols[13], "theta_m_1");
        assert_eq!(cols[36], "omega_l_ref_2");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.csv");
        let mut w = TraceWriter::create_axes(&path, true, 3, true).unwrap();
        let frames = 2 * QUEUE_ROWS as u64 / 3 + 5;
        for k in 0..frames {
            let rows: Vec<TraceRow> = (0..3).map(|j| row(k * 10 + j)).collect();
            w.push_frame(&rows);
        }
        w.finish().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some(h.as_str()));
        let at = |name: &str| cols.iter().position(|c| *c == name).unwrap();
        let mut n = 0;
        for (k, line) in lines.enumerate() {
            let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), cols.len());
            assert_eq!(v[at("t")], row(k as u64 * 10).t);
            for (j, suffix) in ["", "_1", "_2"].into_iter().enumerate() {
                let r = row(k as u64 * 10 + j as u64);
                assert_eq!(v[at(&format!("theta_m{suffix}"))], r.theta_m);
                assert_eq!(v[at(&format!("d_hat{suffix}"))], r.d_hat);
            }
            n += 1;
        }
        assert_eq!(n, frames);
    }

    #[test]
    fn unwritable_trace_names_the_file() {
        let err = TraceWriter::create(Path::new("/nonexistent-dir/t.csv"), false, true)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("/nonexistent-dir/t.csv"), "{err}");
    }
}
