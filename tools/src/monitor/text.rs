//! The monitor without a terminal: one plain line per refresh (`--plain`) and a frame drawn
//! into ratatui's `TestBackend` and returned as text (`--snapshot`, the tests).

use super::draw::draw;
use super::state::{EventLine, MonitorState};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;

/// One line of the state: controller and parameters, cycle, rate, lateness, misses, faults,
/// Δθ against ε and ω_L.
pub fn line(s: &MonitorState) -> String {
    let Some(st) = &s.status else {
        return format!("instance {}: waiting for the bench's status", s.instance);
    };
    let late = s.lateness_us();
    let rate = s
        .loop_rate_hz()
        .map_or("–".to_string(), |r| format!("{r:.1}"));
    let joints: Vec<String> = (0..s.joints).map(|j| joint_text(s, j)).collect();
    format!(
        "cycle {}  t {:.3} s  {} {} Hz ({rate} Hz measured)  lateness p50 {:.1} p99 {:.1} max {:.1} µs  misses {}  faults {}  {} {}  {}",
        st.cycle,
        s.t_last,
        st.mode,
        st.rate_hz,
        late.p50,
        late.p99,
        late.max,
        st.missed_deadlines,
        st.faults,
        st.active.plugin,
        st.active.params,
        joints.join("  "),
    )
}

/// Joint `j`'s part of the plain line: its largest |Δθ| against its ε, its newest ω_L
/// (prefixed `joint j:` when the bench has several).
fn joint_text(s: &MonitorState, j: usize) -> String {
    let eps = s.eps(j).map_or("ε unknown".to_string(), |e| {
        format!("ε {:.3} mrad", e * 1e3)
    });
    let omega = s
        .omega_l(j)
        .last()
        .map_or(String::new(), |p| format!("  ω_L {:.4} rad/s", p.1));
    let which = if s.joints > 1 {
        format!("joint {j}: ")
    } else {
        String::new()
    };
    format!(
        "{which}max|Δθ| {:.3} mrad / {eps}{omega}",
        s.max_abs_dtheta(j) * 1e3
    )
}

/// The plain line of an event.
pub fn event_line(e: &EventLine) -> String {
    let at = e.cycle.map_or(String::new(), |c| format!(" cycle {c}"));
    format!("event #{}{at}: {}", e.seq, e.text)
}

/// One frame of `width × height` cells as text, a line per row (trailing blanks trimmed).
pub fn snapshot(s: &MonitorState, width: u16, height: u16) -> String {
    let mut term = match Terminal::new(TestBackend::new(width, height)) {
        Ok(t) => t,
        Err(never) => match never {},
    };
    // TestBackend's drawing cannot fail (its error type is uninhabited).
    let frame = match term.draw(|f| draw(f, s)) {
        Ok(f) => f.buffer.clone(),
        Err(never) => match never {},
    };
    buffer_text(&frame)
}

/// The text of `buf`, a line per row.
pub fn buffer_text(buf: &Buffer) -> String {
    let w = buf.area.width as usize;
    let mut out = String::new();
    for row in buf.content().chunks(w.max(1)) {
        let line: String = row.iter().map(|c| c.symbol()).collect();
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}
