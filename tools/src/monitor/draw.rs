//! Drawing the monitor: one frame from a [`MonitorState`], nothing else (no I/O, no state of
//! its own), so any backend — the terminal or ratatui's `TestBackend` — shows the same.

use super::plot::{decimate, span_labels, symmetric_limit};
use super::state::MonitorState;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph, Wrap};

/// Draws the whole monitor into `frame`.
pub fn draw(frame: &mut Frame, s: &MonitorState) {
    // Several joints: a row each under the loop panel.
    let table = if s.joints > 1 { s.joints as u16 + 2 } else { 0 };
    let [header, top, joints, plots, events, footer] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(10),
        Constraint::Length(table),
        Constraint::Min(12),
        Constraint::Length(7),
        Constraint::Length(1),
    ])
    .areas(frame.area());
    frame.render_widget(Paragraph::new(header_line(s)), header);
    let [ctrl, stats] =
        Layout::horizontal([Constraint::Percentage(45), Constraint::Percentage(55)]).areas(top);
    frame.render_widget(controller_panel(s), ctrl);
    frame.render_widget(loop_panel(s), stats);
    if table > 0 {
        frame.render_widget(joints_panel(s), joints);
    }
    let [dtheta, omega] =
        Layout::vertical([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(plots);
    draw_dtheta(frame, s, dtheta);
    draw_omega(frame, s, omega);
    frame.render_widget(events_panel(s, events), events);
    frame.render_widget(Paragraph::new(footer_line(s)), footer);
}

fn header_line(s: &MonitorState) -> Line<'static> {
    let mut spans = vec![
        Span::styled(
            "backdrive monitor",
            Style::new().add_modifier(Modifier::BOLD),
        ),
        Span::raw(format!("  instance {}", s.instance)),
    ];
    if let Some(st) = &s.status {
        spans.push(Span::raw(format!(
            "  {} {} Hz  cycle {}  t {:.3} s",
            st.mode, st.rate_hz, st.cycle, s.t_last
        )));
    }
    let (word, color) = match s.ended {
        Some(_) => ("  ENDED", Color::Red),
        None => ("  running", Color::Green),
    };
    spans.push(Span::styled(word, Style::new().fg(color)));
    Line::from(spans)
}

fn footer_line(s: &MonitorState) -> Line<'static> {
    let mut spans = vec![Span::raw("q / Esc / Ctrl-C: quit")];
    if s.joints > 1 {
        spans.push(Span::raw(format!(
            "   0–{} / Tab: plot joint (now {})",
            s.joints - 1,
            s.joint
        )));
    }
    if let Some(why) = &s.ended {
        spans.push(Span::styled(
            format!("   bench ended: {why}"),
            Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
        ));
    }
    Line::from(spans)
}

/// `key = value` lines of a JSON object (a non-object as one line).
fn param_lines(params: &serde_json::Value) -> Vec<Line<'static>> {
    match params.as_object() {
        Some(m) if m.is_empty() => vec![Line::raw("  (no parameters)")],
        Some(m) => m
            .iter()
            .map(|(k, v)| Line::raw(format!("  {k} = {v}")))
            .collect(),
        None => vec![Line::raw(format!("  {params}"))],
    }
}

fn controller_panel(s: &MonitorState) -> Paragraph<'static> {
    let block = Block::bordered().title(" controller ");
    let Some(st) = &s.status else {
        return Paragraph::new("waiting for the bench's status…").block(block);
    };
    let a = &st.active;
    let state = serde_json::to_value(a.state).unwrap_or_default();
    let mut lines = vec![Line::from(vec![
        Span::styled(a.plugin.clone(), Style::new().add_modifier(Modifier::BOLD)),
        Span::raw(format!(
            " ({}) since cycle {}",
            state.as_str().unwrap_or(""),
            a.since_cycle
        )),
    ])];
    lines.extend(param_lines(&a.params));
    if let Some(f) = &st.fallback {
        lines.push(Line::raw(format!("fallback {} {}", f.plugin, f.params)));
    }
    if let Some(l) = &s.listing {
        let names: Vec<&str> = l
            .available
            .iter()
            .filter(|p| !p.fixture)
            .map(|p| p.name.as_str())
            .collect();
        lines.push(Line::raw(format!("available: {}", names.join(", "))));
    }
    Paragraph::new(lines)
        .wrap(Wrap { trim: false })
        .block(block)
}

fn loop_panel(s: &MonitorState) -> Paragraph<'static> {
    let block = Block::bordered().title(format!(" loop (last {} cycles) ", s.stats_cycles()));
    let Some(st) = &s.status else {
        return Paragraph::new("").block(block);
    };
    let rate = s
        .loop_rate_hz()
        .map_or("–".to_string(), |r| format!("{r:.1}"));
    let (late, comp) = (s.lateness_us(), s.compute_us());
    let fault = st
        .first_fault
        .as_ref()
        .map_or(String::new(), |(k, m)| format!(", first at cycle {k}: {m}"));
    let lines = vec![
        Line::raw(format!(
            "rate      {} Hz nominal, {rate} Hz measured",
            st.rate_hz
        )),
        Line::raw(format!(
            "lateness  p50 {:.1}  p99 {:.1}  max {:.1} µs",
            late.p50, late.p99, late.max
        )),
        Line::raw(format!(
            "compute   p50 {:.1}  p99 {:.1}  max {:.1} (ever {:.1}) µs",
            comp.p50, comp.p99, comp.max, st.max_compute_us
        )),
        Line::raw(format!(
            "misses    {} total, {} in window",
            st.missed_deadlines,
            s.window_misses()
        )),
        Line::raw(format!("faults    {}{fault}", st.faults)),
        Line::raw(format!(
            "changes   {} swaps, {} sets, {} refused",
            st.swaps, st.param_changes, st.refused
        )),
        Line::raw(plant_line(s)),
        Line::raw(format!(
            "monitor   {} samples, {} not received",
            s.samples, s.samples_missed
        )),
    ];
    Paragraph::new(lines).block(block)
}

/// ε of joint `j` as text.
fn eps_text(s: &MonitorState, j: usize) -> String {
    s.eps(j)
        .map_or("unknown".to_string(), |e| format!("{:.3} mrad", e * 1e3))
}

/// The loop panel's plant line: joint 0's ε and |Δθ|, or where the joints' table is.
fn plant_line(s: &MonitorState) -> String {
    if s.joints > 1 {
        return format!("plant     {} joints (table below)", s.joints);
    }
    format!(
        "plant     ε {}, max |Δθ| {:.3} mrad in window",
        eps_text(s, 0),
        s.max_abs_dtheta(0) * 1e3
    )
}

/// A row per joint: ε, the largest |Δθ| in the window, the newest ω_L; the plotted one marked.
fn joints_panel(s: &MonitorState) -> Paragraph<'static> {
    let lines: Vec<Line> = (0..s.joints)
        .map(|j| {
            let omega = s
                .omega_l(j)
                .last()
                .map_or(String::new(), |p| format!("   ω_L {:.4} rad/s", p.1));
            let text = format!(
                "{} joint {j}   ε {}   max |Δθ| {:.3} mrad in window{omega}",
                if j == s.joint { "▶" } else { " " },
                eps_text(s, j),
                s.max_abs_dtheta(j) * 1e3,
            );
            let style = if j == s.joint {
                Style::new().add_modifier(Modifier::BOLD)
            } else {
                Style::new()
            };
            Line::styled(text, style)
        })
        .collect();
    Paragraph::new(lines).block(Block::bordered().title(" joints "))
}

/// "joint j: " before a plot's title when the bench has several joints.
fn joint_prefix(s: &MonitorState) -> String {
    if s.joints > 1 {
        format!(" joint {}:", s.joint)
    } else {
        String::new()
    }
}

/// The plot's x axis: the last window of plant time.
fn time_axis(s: &MonitorState) -> Axis<'static> {
    let hi = s.t_last.max(s.window_s);
    let lo = hi - s.window_s;
    Axis::default()
        .bounds([lo, hi])
        .labels(span_labels(lo, hi, 3, 2, " s"))
}

fn draw_dtheta(frame: &mut Frame, s: &MonitorState, area: Rect) {
    let width = area.width as usize * 2;
    let j = s.joint;
    let pts: Vec<(f64, f64)> = s.dtheta(j).map(|&(t, v)| (t, v * 1e3)).collect();
    let pts = decimate(&pts, width);
    let max = s.max_abs_dtheta(j) * 1e3;
    let prefix = joint_prefix(s);
    // With ε known the bounds are a multiple of 2ε, so the labels at ±L/2 read ±ε.
    let (lim, title, eps_lines) = match s.eps(j) {
        Some(e) if e > 0.0 => {
            let e = e * 1e3;
            let lim = 2.0 * e * (max / (2.0 * e)).ceil().max(1.0);
            let (x0, x1) = (s.t_last - s.window_s, s.t_last.max(s.window_s));
            let t = format!("{prefix} Δθ [mrad] against ±ε = ±{e:.3} mrad ");
            (lim, t, Some([[(x0, e), (x1, e)], [(x0, -e), (x1, -e)]]))
        }
        _ => (
            symmetric_limit(max),
            format!("{prefix} Δθ [mrad] (ε unknown: the bench did not report plant.backlash_eps) "),
            None,
        ),
    };
    let source = if s.dtheta_from_truth {
        "Δθ (true)"
    } else {
        "Δθ (encoders)"
    };
    let mut sets = vec![series(source, Color::Cyan, &pts)];
    if let Some(lines) = &eps_lines {
        for (name, line) in ["+ε", "−ε"].into_iter().zip(lines) {
            sets.push(series(name, Color::Red, line));
        }
    }
    frame.render_widget(chart(sets, title, s, lim, 5), area);
}

fn draw_omega(frame: &mut Frame, s: &MonitorState, area: Rect) {
    let width = area.width as usize * 2;
    let omega: Vec<(f64, f64)> = s.omega_l(s.joint).copied().collect();
    let model: Vec<(f64, f64)> = s.omega_model(s.joint).copied().collect();
    let (omega, model) = (decimate(&omega, width), decimate(&model, width));
    let max = omega
        .iter()
        .chain(&model)
        .fold(0.0f64, |m, p| m.max(p.1.abs()));
    let lim = symmetric_limit(max);
    let title = if omega.is_empty() {
        " ω_L [rad/s] (no ground truth: not a simulator, or none yet) "
    } else {
        " ω_L [rad/s] (true) and the model 1/(J_L s + D_L) "
    };
    let title = format!("{}{title}", joint_prefix(s));
    // ω_L drawn last: where it equals the model (the proposed method's point) it shows.
    let sets = vec![
        series("model", Color::Magenta, &model),
        series("ω_L", Color::Yellow, &omega),
    ];
    frame.render_widget(chart(sets, title, s, lim, 3), area);
}

/// A line through `data`, named in the legend.
fn series<'a>(name: &'static str, color: Color, data: &'a [(f64, f64)]) -> Dataset<'a> {
    Dataset::default()
        .name(name)
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(Style::new().fg(color))
        .data(data)
}

/// A chart over the time window with y bounds ±`lim` and `labels` labels on them.
fn chart<'a>(
    sets: Vec<Dataset<'a>>,
    title: String,
    s: &MonitorState,
    lim: f64,
    labels: usize,
) -> Chart<'a> {
    Chart::new(sets)
        .block(Block::bordered().title(title))
        .x_axis(time_axis(s))
        .y_axis(
            Axis::default()
                .bounds([-lim, lim])
                .labels(span_labels(-lim, lim, labels, 3, "")),
        )
}

fn events_panel(s: &MonitorState, area: Rect) -> Paragraph<'static> {
    let rows = area.height.saturating_sub(2) as usize;
    let mut lines: Vec<Line> = s
        .events()
        .rev()
        .take(rows)
        .map(|e| {
            let at = e.cycle.map_or(String::new(), |c| format!("cycle {c}  "));
            Line::raw(format!("#{} {at}{}", e.seq, e.text))
        })
        .collect();
    lines.reverse();
    let title = format!(" events ({} since the monitor started) ", s.events_seen);
    Paragraph::new(lines).block(Block::bordered().title(title))
}
