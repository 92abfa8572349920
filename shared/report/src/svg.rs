//! Small, dependency-free SVG charts: line/point plots with event markers, bar charts,
//! histograms and lane timelines. Each function returns one self-contained `<svg>` element
//! (inline styles, no script, no external font), so a report page opens in any browser
//! offline and the charts can be checked as text in tests.

use std::fmt::Write as _;

/// Width of every chart, SVG user units (pixels at 100 % zoom).
pub const WIDTH: f64 = 760.0;
const MARGIN_L: f64 = 64.0;
const MARGIN_R: f64 = 16.0;
const MARGIN_T: f64 = 30.0;
const MARGIN_B: f64 = 44.0;

/// Colours of series in the order they are handed out (colour-blind safe, Okabe–Ito).
pub const PALETTE: [&str; 7] = [
    "#0072b2", "#d55e00", "#009e73", "#cc79a7", "#e69f00", "#56b4e9", "#000000",
];

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Straight segments between points; a non-finite y breaks the line.
    Line,
    /// A dot per point.
    Points,
}

/// One named series of (x, y) points.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// CSS colour.
    pub color: String,
    /// Points; non-finite values are gaps.
    pub points: Vec<(f64, f64)>,
    /// Drawing style.
    pub style: Style,
}

/// A vertical event line at `x` (a stop step, a roll-back, a fault).
#[derive(Debug, Clone)]
pub struct Marker {
    /// Position on the x axis.
    pub x: f64,
    /// Short label drawn at the top of the line.
    pub label: String,
    /// CSS colour.
    pub color: String,
}

/// An x/y chart.
#[derive(Debug, Clone, Default)]
pub struct Plot {
    /// `id` of the `<svg>` element (tests and the page's table of contents find plots by it).
    pub id: String,
    /// Title drawn above the plot area.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Height of the whole chart.
    pub height: f64,
    /// Series, drawn in order.
    pub series: Vec<Series>,
    /// Vertical event lines.
    pub markers: Vec<Marker>,
    /// Same scale on both axes (a top view of a trajectory).
    pub equal_aspect: bool,
    /// Start the y axis at zero when all values are positive.
    pub y_from_zero: bool,
}

/// Escapes text for SVG/HTML content and attribute values.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// "Nice" tick positions covering `[lo, hi]` (1, 2, 5 × 10^k steps, about `n` of them).
pub fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo || n == 0 {
        return vec![lo];
    }
    let raw = (hi - lo) / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() * step;
    let mut t = Vec::new();
    let mut v = first;
    while v <= hi + step * 1e-9 && t.len() < 50 {
        t.push(if v.abs() < step * 1e-9 { 0.0 } else { v });
        v += step;
    }
    t
}

/// A tick label: integers without decimals, others with as few as the step needs.
pub fn tick_label(v: f64) -> String {
    if (v == v.round() && v.abs() < 1e9) || v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').to_string()
    }
}

/// Linear map from data to pixels.
#[derive(Debug, Clone, Copy)]
struct Axis {
    lo: f64,
    hi: f64,
    p0: f64,
    p1: f64,
}

impl Axis {
    fn px(&self, v: f64) -> f64 {
        self.p0 + (v - self.lo) / (self.hi - self.lo) * (self.p1 - self.p0)
    }
}

fn range<I: Iterator<Item = f64>>(it: I) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in it.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return None;
    }
    if hi == lo {
        let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 0.05 };
        return Some((lo - pad, hi + pad));
    }
    Some((lo, hi))
}

fn open_svg(o: &mut String, id: &str, height: f64, title: &str) {
    let _ = write!(
        o,
        r#"<svg xmlns="http://www.w3.org/2000/svg" id="{}" class="chart" width="{WIDTH}" height="{height}" viewBox="0 0 {WIDTH} {height}" font-family="sans-serif" font-size="11">"#,
        escape(id)
    );
    let _ = write!(
        o,
        r#"<text x="{}" y="18" font-size="13" font-weight="bold">{}</text>"#,
        MARGIN_L,
        escape(title)
    );
}

fn axes(o: &mut String, x: &Axis, y: &Axis, labels: (&str, &str), ticks_on: (bool, bool)) {
    let (x_label, y_label) = labels;
    let (x_ticks, y_ticks) = ticks_on;
    let _ = write!(
        o,
        r##"<rect x="{}" y="{}" width="{}" height="{}" fill="none" stroke="#888"/>"##,
        x.p0,
        y.p1,
        x.p1 - x.p0,
        y.p0 - y.p1
    );
    for t in ticks(y.lo, y.hi, 5).into_iter().filter(|_| y_ticks) {
        let py = y.px(t);
        let _ = write!(
            o,
            r##"<line x1="{}" y1="{py:.1}" x2="{}" y2="{py:.1}" stroke="#e4e4e4"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##,
            x.p0,
            x.p1,
            x.p0 - 4.0,
            py + 4.0,
            tick_label(t)
        );
    }
    if x_ticks {
        for t in ticks(x.lo, x.hi, 8) {
            let px = x.px(t);
            let _ = write!(
                o,
                r##"<line x1="{px:.1}" y1="{}" x2="{px:.1}" y2="{}" stroke="#e4e4e4"/><text x="{px:.1}" y="{}" text-anchor="middle">{}</text>"##,
                y.p0,
                y.p1,
                y.p0 + 14.0,
                tick_label(t)
            );
        }
    }
    let _ = write!(
        o,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
        (x.p0 + x.p1) / 2.0,
        y.p0 + 32.0,
        escape(x_label)
    );
    let _ = write!(
        o,
        r#"<text transform="translate(14 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
        (y.p0 + y.p1) / 2.0,
        escape(y_label)
    );
}

fn legend(o: &mut String, names: &[(&str, &str)]) {
    let mut lx = WIDTH - MARGIN_R;
    for (name, color) in names.iter().rev() {
        let w = 20.0 + 6.0 * name.chars().count() as f64;
        lx -= w;
        let _ = write!(
            o,
            r#"<rect x="{lx:.1}" y="9" width="10" height="10" fill="{}"/><text x="{:.1}" y="18">{}</text>"#,
            escape(color),
            lx + 13.0,
            escape(name)
        );
    }
}

impl Plot {
    /// Renders the chart. A plot without one finite point renders as an empty frame with
    /// "no data", so a section never silently disappears.
    pub fn render(&self) -> String {
        let height = if self.height > 0.0 {
            self.height
        } else {
            300.0
        };
        let mut o = String::new();
        open_svg(&mut o, &self.id, height, &self.title);
        let xs = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .chain(self.markers.iter().map(|m| m.x));
        let ys = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().filter(|p| p.0.is_finite()).map(|p| p.1));
        let (Some((mut x0, mut x1)), Some((mut y0, mut y1))) = (range(xs), range(ys)) else {
            close_empty(&mut o, height);
            return o;
        };
        if self.y_from_zero && y0 > 0.0 {
            y0 = 0.0;
        }
        let (px0, px1) = (MARGIN_L, WIDTH - MARGIN_R);
        let (py0, py1) = (height - MARGIN_B, MARGIN_T);
        if self.equal_aspect {
            // Widen the shorter data range so one metre is as long on both axes.
            let sx = (x1 - x0) / (px1 - px0);
            let sy = (y1 - y0) / (py0 - py1);
            let s = sx.max(sy);
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            x0 = cx - s * (px1 - px0) / 2.0;
            x1 = cx + s * (px1 - px0) / 2.0;
            y0 = cy - s * (py0 - py1) / 2.0;
            y1 = cy + s * (py0 - py1) / 2.0;
        } else {
            let pad = (y1 - y0) * 0.05;
            y1 += pad;
            if !(self.y_from_zero && y0 == 0.0) {
                y0 -= pad;
            }
        }
        let x = Axis {
            lo: x0,
            hi: x1,
            p0: px0,
            p1: px1,
        };
        let y = Axis {
            lo: y0,
            hi: y1,
            p0: py0,
            p1: py1,
        };
        axes(&mut o, &x, &y, (&self.x_label, &self.y_label), (true, true));
        for m in &self.markers {
            let px = x.px(m.x);
            let _ = write!(
                o,
                r#"<line class="marker" x1="{px:.1}" y1="{}" x2="{px:.1}" y2="{}" stroke="{}" stroke-dasharray="4 3"/><text x="{:.1}" y="{}" fill="{}" font-size="10">{}</text>"#,
                y.p0,
                y.p1,
                escape(&m.color),
                px + 2.0,
                y.p1 + 10.0,
                escape(&m.color),
                escape(&m.label)
            );
        }
        for s in &self.series {
            let color = escape(&s.color);
            match s.style {
                Style::Line => {
                    let mut d = String::new();
                    let mut pen_down = false;
                    for &(vx, vy) in &s.points {
                        if !(vx.is_finite() && vy.is_finite()) {
                            pen_down = false;
                            continue;
                        }
                        let cmd = if pen_down { 'L' } else { 'M' };
                        let _ = write!(d, "{cmd}{:.1} {:.1}", x.px(vx), y.px(vy));
                        pen_down = true;
                    }
                    let _ = write!(
                        o,
                        r#"<path class="series" d="{d}" fill="none" stroke="{color}" stroke-width="1.4"/>"#
                    );
                }
                Style::Points => {
                    let _ = write!(o, r#"<g class="series" fill="{color}">"#);
                    for &(vx, vy) in &s.points {
                        if vx.is_finite() && vy.is_finite() {
                            let _ = write!(
                                o,
                                r#"<circle cx="{:.1}" cy="{:.1}" r="2.2"/>"#,
                                x.px(vx),
                                y.px(vy)
                            );
                        }
                    }
                    o.push_str("</g>");
                }
            }
        }
        let names: Vec<(&str, &str)> = self
            .series
            .iter()
            .map(|s| (s.name.as_str(), s.color.as_str()))
            .collect();
        legend(&mut o, &names);
        o.push_str("</svg>");
        o
    }
}

/// One group of bars (one colour) in a [`bar_chart`].
#[derive(Debug, Clone)]
pub struct BarGroup {
    /// Legend label.
    pub name: String,
    /// CSS colour.
    pub color: String,
    /// One value per category (non-finite: no bar).
    pub values: Vec<f64>,
}

/// Ends a chart that has nothing to draw with a visible "no data".
fn close_empty(o: &mut String, height: f64) {
    let _ = write!(
        o,
        r##"<text x="{}" y="{}" fill="#888">no data</text></svg>"##,
        WIDTH / 2.0,
        height / 2.0
    );
}

/// The largest finite value of any group (0 if none).
fn largest(groups: &[BarGroup]) -> f64 {
    groups
        .iter()
        .flat_map(|g| g.values.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
}

/// A legend for bar groups, only when there is more than one.
fn group_legend(o: &mut String, groups: &[BarGroup]) {
    if groups.len() > 1 {
        let names: Vec<(&str, &str)> = groups
            .iter()
            .map(|g| (g.name.as_str(), g.color.as_str()))
            .collect();
        legend(o, &names);
    }
}

/// Grouped vertical bars over named categories (CPU per service, latency percentiles per
/// stage, histogram buckets). Each bar carries a `<title>` with its exact value.
pub fn bar_chart(
    id: &str,
    title: &str,
    y_label: &str,
    categories: &[String],
    groups: &[BarGroup],
) -> String {
    let height = 220.0;
    let mut o = String::new();
    open_svg(&mut o, id, height, title);
    let top = largest(groups);
    if categories.is_empty() || top <= 0.0 {
        close_empty(&mut o, height);
        return o;
    }
    let x = Axis {
        lo: 0.0,
        hi: categories.len() as f64,
        p0: MARGIN_L,
        p1: WIDTH - MARGIN_R,
    };
    let y = Axis {
        lo: 0.0,
        hi: top * 1.08,
        p0: height - MARGIN_B,
        p1: MARGIN_T,
    };
    axes(&mut o, &x, &y, ("", y_label), (false, true));
    let slot = (x.p1 - x.p0) / categories.len() as f64;
    let bar_w = slot * 0.8 / groups.len().max(1) as f64;
    for (ci, cat) in categories.iter().enumerate() {
        let sx = x.p0 + ci as f64 * slot;
        for (gi, g) in groups.iter().enumerate() {
            let Some(&v) = g.values.get(ci) else { continue };
            if !v.is_finite() || v <= 0.0 {
                continue;
            }
            let bx = sx + slot * 0.1 + gi as f64 * bar_w;
            let by = y.px(v);
            let _ = write!(
                o,
                r#"<rect class="bar" x="{bx:.1}" y="{by:.1}" width="{:.1}" height="{:.1}" fill="{}"><title>{}: {}</title></rect>"#,
                bar_w.max(1.0),
                (y.p0 - by).max(0.5),
                escape(&g.color),
                escape(&format!("{cat} {}", g.name)),
                tick_label(v)
            );
        }
        let _ = write!(
            o,
            r#"<text x="{:.1}" y="{}" text-anchor="middle" font-size="10">{}</text>"#,
            sx + slot / 2.0,
            y.p0 + 14.0,
            escape(cat)
        );
    }
    group_legend(&mut o, groups);
    o.push_str("</svg>");
    o
}

/// Grouped horizontal bars, one row per category with its label on the left: for many
/// categories with long names (latency per stage and topic). Values ≤ 0 or non-finite draw
/// no bar; each bar carries a `<title>` with its exact value.
pub fn hbar_chart(
    id: &str,
    title: &str,
    x_label: &str,
    categories: &[String],
    groups: &[BarGroup],
) -> String {
    let row_h = 8.0 + 7.0 * groups.len().max(1) as f64;
    let height = MARGIN_T + MARGIN_B + row_h * categories.len().max(1) as f64;
    let mut o = String::new();
    open_svg(&mut o, id, height, title);
    let top = largest(groups);
    if categories.is_empty() || top <= 0.0 {
        close_empty(&mut o, height);
        return o;
    }
    let x = Axis {
        lo: 0.0,
        hi: top * 1.05,
        p0: MARGIN_L + 150.0,
        p1: WIDTH - MARGIN_R,
    };
    let y = Axis {
        lo: 0.0,
        hi: categories.len() as f64,
        p0: height - MARGIN_B,
        p1: MARGIN_T,
    };
    axes(&mut o, &x, &y, (x_label, ""), (true, false));
    let bar_h = (row_h - 6.0) / groups.len().max(1) as f64;
    for (ci, cat) in categories.iter().enumerate() {
        let row_top = MARGIN_T + ci as f64 * row_h;
        let _ = write!(
            o,
            r#"<text x="{}" y="{:.1}" text-anchor="end" font-size="10">{}</text>"#,
            x.p0 - 4.0,
            row_top + row_h / 2.0 + 3.5,
            escape(cat)
        );
        for (gi, g) in groups.iter().enumerate() {
            let Some(&v) = g.values.get(ci) else { continue };
            if !v.is_finite() || v <= 0.0 {
                continue;
            }
            let _ = write!(
                o,
                r#"<rect class="bar" x="{:.1}" y="{:.1}" width="{:.1}" height="{bar_h:.1}" fill="{}"><title>{}: {}</title></rect>"#,
                x.p0,
                row_top + 3.0 + gi as f64 * bar_h,
                (x.px(v) - x.p0).max(0.5),
                escape(&g.color),
                escape(&format!("{cat} {}", g.name)),
                tick_label(v)
            );
        }
    }
    group_legend(&mut o, groups);
    o.push_str("</svg>");
    o
}

/// One row of a [`timeline`].
#[derive(Debug, Clone)]
pub struct Lane {
    /// Row label.
    pub name: String,
    /// Intervals `(start, end, colour, tooltip)`.
    pub spans: Vec<(f64, f64, String, String)>,
    /// Instants `(x, colour, tooltip)`, drawn as diamonds.
    pub events: Vec<(f64, String, String)>,
}

/// Rows of intervals and instants over a shared x axis (a fault timeline: when each service
/// was down, when faults were injected, detected and restarted).
pub fn timeline(
    id: &str,
    title: &str,
    x_label: &str,
    x_range: (f64, f64),
    lanes: &[Lane],
) -> String {
    let row_h = 26.0;
    let height = MARGIN_T + MARGIN_B + row_h * lanes.len().max(1) as f64;
    let mut o = String::new();
    open_svg(&mut o, id, height, title);
    let (lo, hi) = if x_range.1 > x_range.0 {
        x_range
    } else {
        (x_range.0, x_range.0 + 1.0)
    };
    let x = Axis {
        lo,
        hi,
        p0: MARGIN_L + 40.0,
        p1: WIDTH - MARGIN_R,
    };
    let y = Axis {
        lo: 0.0,
        hi: lanes.len().max(1) as f64,
        p0: height - MARGIN_B,
        p1: MARGIN_T,
    };
    axes(&mut o, &x, &y, (x_label, ""), (true, false));
    for (li, lane) in lanes.iter().enumerate() {
        let top = MARGIN_T + li as f64 * row_h;
        let _ = write!(
            o,
            r#"<text x="{}" y="{:.1}" text-anchor="end">{}</text>"#,
            x.p0 - 6.0,
            top + row_h / 2.0 + 4.0,
            escape(&lane.name)
        );
        for (s, e, color, tip) in &lane.spans {
            let (a, b) = (x.px(s.max(lo)), x.px(e.min(hi)));
            let _ = write!(
                o,
                r#"<rect class="span" x="{a:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{}" opacity="0.75"><title>{}</title></rect>"#,
                top + 4.0,
                (b - a).max(1.5),
                row_h - 8.0,
                escape(color),
                escape(tip)
            );
        }
        for (ex, color, tip) in &lane.events {
            let px = x.px(*ex);
            let cy = top + row_h / 2.0;
            let _ = write!(
                o,
                r##"<path class="event" d="M{px:.1} {:.1}L{:.1} {cy:.1}L{px:.1} {:.1}L{:.1} {cy:.1}Z" fill="{}" stroke="#000" stroke-width="0.5"><title>{}</title></path>"##,
                cy - 6.0,
                px + 5.0,
                cy + 6.0,
                px - 5.0,
                escape(color),
                escape(tip)
            );
        }
    }
    o.push_str("</svg>");
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(0.013, 0.087, 4);
        assert!(t.iter().all(|v| (0.013..=0.087).contains(v)));
        assert_eq!(t.len(), 4, "{t:?}");
        assert_eq!(ticks(3.0, 3.0, 4), vec![3.0]);
    }

    #[test]
    fn a_nan_breaks_the_line_into_two_subpaths() {
        let p = Plot {
            id: "p".into(),
            series: vec![Series {
                name: "s".into(),
                color: PALETTE[0].into(),
                points: vec![
                    (0.0, 1.0),
                    (1.0, 2.0),
                    (2.0, f64::NAN),
                    (3.0, 1.0),
                    (4.0, 0.5),
                ],
                style: Style::Line,
            }],
            ..Default::default()
        };
        let svg = p.render();
        let d = svg.split(" d=\"").nth(1).and_then(|s| s.split('"').next());
        let d = d.expect("a path");
        assert_eq!(d.matches('M').count(), 2, "{d}");
        assert_eq!(d.matches('L').count(), 2, "{d}");
    }

    #[test]
    fn an_empty_plot_says_no_data_instead_of_vanishing() {
        let svg = Plot {
            id: "empty".into(),
            title: "t".into(),
            ..Default::default()
        }
        .render();
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
        assert!(svg.contains("no data"));
    }

    #[test]
    fn text_is_escaped() {
        let svg = bar_chart(
            "b",
            "a < b & \"c\"",
            "ms",
            &["x<y".to_string()],
            &[BarGroup {
                name: "g".into(),
                color: "red".into(),
                values: vec![2.0],
            }],
        );
        assert!(svg.contains("a &lt; b &amp; &quot;c&quot;"));
        assert!(svg.contains("x&lt;y"));
        assert!(!svg.contains("x<y"));
    }

    #[test]
    fn equal_aspect_gives_one_scale_on_both_axes() {
        // A 10 m × 1 m rectangle: with equal aspect its corners are 10× farther apart in x
        // than in y on screen.
        let p = Plot {
            id: "top".into(),
            equal_aspect: true,
            series: vec![Series {
                name: "t".into(),
                color: "k".into(),
                points: vec![(0.0, 0.0), (10.0, 1.0)],
                style: Style::Points,
            }],
            ..Default::default()
        };
        let svg = p.render();
        let coords: Vec<f64> = svg
            .split("<circle ")
            .skip(1)
            .flat_map(|c| {
                let cx = c
                    .split("cx=\"")
                    .nth(1)?
                    .split('"')
                    .next()?
                    .parse::<f64>()
                    .ok()?;
                let cy = c
                    .split("cy=\"")
                    .nth(1)?
                    .split('"')
                    .next()?
                    .parse::<f64>()
                    .ok()?;
                Some([cx, cy])
            })
            .flatten()
            .collect();
        assert_eq!(coords.len(), 4);
        let (dx, dy) = ((coords[2] - coords[0]).abs(), (coords[3] - coords[1]).abs());
        assert!((dx / dy - 10.0).abs() < 0.2, "dx {dx} dy {dy}");
    }
}
