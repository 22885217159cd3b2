//! The study report's figures as plain SVG: box plots over worlds and conditions (the
//! paper's Fig. 7) and paths drawn over a world (its Fig. 6). Text output with fixed
//! precision, so the same results draw the same bytes.

use std::fmt::Write;

use super::stats::Distribution;
use crate::world::World;

/// Colours of the conditions, in order (colour-blind safe, Okabe–Ito).
pub const PALETTE: [&str; 8] = [
    "#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442", "#000000",
];

/// Width of one legend entry of a box plot.
const LEGEND_W: f64 = 200.0;

/// An SVG document being drawn.
struct Svg {
    width: f64,
    height: f64,
    body: String,
}

impl Svg {
    fn new(width: f64, height: f64) -> Svg {
        Svg {
            width,
            height,
            body: String::new(),
        }
    }

    fn line(&mut self, x1: f64, y1: f64, x2: f64, y2: f64, style: &str) {
        let _ = writeln!(
            self.body,
            r#"<line x1="{x1:.1}" y1="{y1:.1}" x2="{x2:.1}" y2="{y2:.1}" {style}/>"#
        );
    }

    fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, style: &str) {
        let _ = writeln!(
            self.body,
            r#"<rect x="{x:.1}" y="{y:.1}" width="{:.1}" height="{:.1}" {style}/>"#,
            w.max(0.0),
            h.max(0.0)
        );
    }

    fn text(&mut self, x: f64, y: f64, anchor: &str, size: f64, text: &str) {
        let _ = writeln!(
            self.body,
            r#"<text x="{x:.1}" y="{y:.1}" text-anchor="{anchor}" font-size="{size:.0}">{}</text>"#,
            escape(text)
        );
    }

    fn polyline(&mut self, points: impl Iterator<Item = (f64, f64)>, style: &str) {
        let pts = points_attr(points);
        let _ = writeln!(
            self.body,
            r#"<polyline points="{pts}" fill="none" {style}/>"#
        );
    }

    fn polygon(&mut self, points: impl Iterator<Item = (f64, f64)>, style: &str) {
        let pts = points_attr(points);
        let _ = writeln!(self.body, r#"<polygon points="{pts}" {style}/>"#);
    }

    fn finish(self) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" \
             viewBox=\"0 0 {w:.0} {h:.0}\" font-family=\"sans-serif\">\n\
             <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n{}</svg>\n",
            self.body,
            w = self.width,
            h = self.height
        )
    }
}

/// An SVG `points` attribute: `x,y` pairs to 0.1 px, space-separated.
fn points_attr(points: impl Iterator<Item = (f64, f64)>) -> String {
    let mut pts = String::new();
    for (x, y) in points {
        if !pts.is_empty() {
            pts.push(' ');
        }
        let _ = write!(pts, "{x:.1},{y:.1}");
    }
    pts
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Round tick values covering `[lo, hi]`: about five steps of 1, 2 or 5 × 10^k.
pub fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-9);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).floor() * step;
    let mut out = Vec::new();
    let mut k = 0.0;
    loop {
        let v = first + k * step;
        if v > hi + step * 1e-6 {
            break;
        }
        if v >= lo - step * 1e-6 {
            out.push(if v.abs() < step * 1e-9 { 0.0 } else { v });
        }
        k += 1.0;
    }
    out
}

/// One box of a [`box_plot`].
#[derive(Debug, Clone)]
pub struct BoxEntry {
    /// Legend name (a condition); entries of the same name share a colour.
    pub series: String,
    /// The distribution (a box from q1 to q3, the median, whiskers to min and max).
    pub dist: Distribution,
    /// Drawn as mean ± sd with a dashed outline instead (a published figure, not a sample).
    pub reference: bool,
}

/// A box plot: a group per world (x), a box per condition within it, `y` the metric.
pub fn box_plot(title: &str, y_label: &str, groups: &[(String, Vec<BoxEntry>)]) -> String {
    let series: Vec<String> = {
        let mut s: Vec<String> = Vec::new();
        for e in groups.iter().flat_map(|(_, es)| es) {
            if !s.contains(&e.series) {
                s.push(e.series.clone());
            }
        }
        s
    };
    let colour = |name: &str| {
        let i = series.iter().position(|s| s == name).unwrap_or(0);
        PALETTE[i % PALETTE.len()]
    };
    let (lo, hi) = groups
        .iter()
        .flat_map(|(_, es)| es)
        .flat_map(|e| {
            if e.reference {
                [e.dist.mean - e.dist.sd, e.dist.mean + e.dist.sd]
            } else {
                [e.dist.min, e.dist.max]
            }
        })
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let (lo, hi) = if lo.is_finite() {
        (lo.min(0.0), if hi > lo { hi * 1.05 } else { lo + 1.0 })
    } else {
        (0.0, 1.0)
    };
    let ticks = ticks(lo, hi);
    let lo = ticks.first().copied().unwrap_or(lo).min(lo);
    let hi = ticks.last().copied().unwrap_or(hi).max(hi);
    let box_w = 18.0;
    let group_w: Vec<f64> = groups
        .iter()
        .map(|(_, es)| es.len() as f64 * (box_w + 6.0) + 24.0)
        .collect();
    let (left, right, top, bottom) = (60.0, 20.0, 40.0, 70.0);
    // Wide enough for the title and three legend entries a row.
    let plot_w: f64 = group_w.iter().sum::<f64>().max(3.0 * LEGEND_W);
    let plot_h = 260.0;
    let legend_h = 18.0 * series.len().div_ceil(3) as f64;
    let mut svg = Svg::new(left + plot_w + right, top + plot_h + bottom + legend_h);
    let y = |v: f64| top + plot_h * (1.0 - (v - lo) / (hi - lo));
    svg.text(left, 22.0, "start", 15.0, title);
    for t in &ticks {
        svg.line(left, y(*t), left + plot_w, y(*t), r##"stroke="#ddd""##);
        svg.text(left - 6.0, y(*t) + 4.0, "end", 11.0, &format_tick(*t));
    }
    svg.line(left, top, left, top + plot_h, r#"stroke="black""#);
    svg.line(
        left,
        top + plot_h,
        left + plot_w,
        top + plot_h,
        r#"stroke="black""#,
    );
    let _ = writeln!(
        svg.body,
        r#"<text x="14" y="{:.1}" text-anchor="middle" font-size="12" transform="rotate(-90 14 {:.1})">{}</text>"#,
        top + plot_h / 2.0,
        top + plot_h / 2.0,
        escape(y_label)
    );
    let mut x0 = left;
    for ((name, entries), w) in groups.iter().zip(&group_w) {
        let mut x = x0 + 12.0;
        for e in entries {
            let c = colour(&e.series);
            let mid = x + box_w / 2.0;
            let d = &e.dist;
            if d.n == 0 {
                svg.text(mid, y(lo) - 4.0, "middle", 10.0, "n/a");
            } else if e.reference {
                let style = format!(r#"stroke="{c}" fill="none" stroke-dasharray="4 2""#);
                svg.rect(
                    x,
                    y(d.mean + d.sd),
                    box_w,
                    y(d.mean - d.sd) - y(d.mean + d.sd),
                    &style,
                );
                svg.line(
                    x,
                    y(d.mean),
                    x + box_w,
                    y(d.mean),
                    &format!(r#"stroke="{c}" stroke-width="2""#),
                );
            } else {
                let stroke = format!(r#"stroke="{c}""#);
                svg.line(mid, y(d.max), mid, y(d.q3), &stroke);
                svg.line(mid, y(d.q1), mid, y(d.min), &stroke);
                svg.line(x + 4.0, y(d.max), x + box_w - 4.0, y(d.max), &stroke);
                svg.line(x + 4.0, y(d.min), x + box_w - 4.0, y(d.min), &stroke);
                svg.rect(
                    x,
                    y(d.q3),
                    box_w,
                    y(d.q1) - y(d.q3),
                    &format!(r#"stroke="{c}" fill="{c}" fill-opacity="0.25""#),
                );
                svg.line(
                    x,
                    y(d.median),
                    x + box_w,
                    y(d.median),
                    &format!(r#"stroke="{c}" stroke-width="2""#),
                );
            }
            x += box_w + 6.0;
        }
        svg.text(x0 + w / 2.0, top + plot_h + 18.0, "middle", 12.0, name);
        svg.line(
            x0 + w,
            top + plot_h,
            x0 + w,
            top + plot_h + 6.0,
            r#"stroke="black""#,
        );
        x0 += w;
    }
    for (i, s) in series.iter().enumerate() {
        let lx = left + (i % 3) as f64 * LEGEND_W;
        let ly = top + plot_h + 44.0 + 18.0 * (i / 3) as f64;
        let c = colour(s);
        svg.rect(
            lx,
            ly - 10.0,
            12.0,
            12.0,
            &format!(r#"fill="{c}" fill-opacity="0.5" stroke="{c}""#),
        );
        svg.text(lx + 18.0, ly, "start", 12.0, s);
    }
    svg.finish()
}

fn format_tick(v: f64) -> String {
    if v.abs() >= 10.0 || v == v.round() {
        format!("{v:.0}")
    } else if (v * 10.0).round() == v * 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Paths over a world: one panel per entry (a condition), each with its paths (the base
/// centre's, metres) drawn over the world's walls and boxes, with the guide path dashed.
pub fn paths_plot(title: &str, world: &World, panels: &[(String, Vec<&[[f32; 2]]>)]) -> String {
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for w in &world.walls {
        for p in [w.segment.a, w.segment.b] {
            xmin = xmin.min(p.x);
            xmax = xmax.max(p.x);
            ymin = ymin.min(p.y);
            ymax = ymax.max(p.y);
        }
    }
    if !xmin.is_finite() {
        (xmin, xmax, ymin, ymax) = (-1.0, 1.0, -1.0, 1.0);
    }
    let (pad, scale) = (0.2, 60.0);
    let (pw, ph) = (
        (xmax - xmin + 2.0 * pad) * scale,
        (ymax - ymin + 2.0 * pad) * scale,
    );
    let (gap, top) = (20.0, 50.0);
    let n = panels.len().max(1) as f64;
    let mut svg = Svg::new(n * pw + (n + 1.0) * gap, ph + top + gap);
    svg.text(gap, 22.0, "start", 15.0, title);
    for (i, (name, paths)) in panels.iter().enumerate() {
        let ox = gap + i as f64 * (pw + gap);
        let map = |x: f64, y: f64| {
            (
                ox + (x - xmin + pad) * scale,
                top + (ymax + pad - y) * scale,
            )
        };
        let c = PALETTE[i % PALETTE.len()];
        svg.text(ox, top - 8.0, "start", 13.0, name);
        for b in &world.boxes {
            let poly = b.polygon();
            svg.polygon(
                poly.vertices().iter().map(|p| map(p.x, p.y)),
                r##"fill="#bbb" stroke="none""##,
            );
        }
        for w in &world.walls {
            let (a, b) = (
                map(w.segment.a.x, w.segment.a.y),
                map(w.segment.b.x, w.segment.b.y),
            );
            svg.line(a.0, a.1, b.0, b.1, r#"stroke="black" stroke-width="2""#);
        }
        if let Some(path) = world.path("guide") {
            svg.polyline(
                path.points().map(|p| map(p.x, p.y)),
                r##"stroke="#888" stroke-dasharray="5 4""##,
            );
        }
        for path in paths {
            svg.polyline(
                path.iter().map(|p| map(f64::from(p[0]), f64::from(p[1]))),
                &format!(r#"stroke="{c}" stroke-opacity="0.45" stroke-width="1.5""#),
            );
        }
    }
    svg.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 47.0), vec![0.0, 10.0, 20.0, 30.0, 40.0]);
        let unit = ticks(0.0, 1.0);
        assert_eq!(unit.len(), 6);
        assert!(
            unit.iter()
                .enumerate()
                .all(|(i, v)| (v - 0.2 * i as f64).abs() < 1e-12)
        );
        let t = ticks(3.0, 240.0);
        assert_eq!(t.first(), Some(&50.0));
        assert!(t.windows(2).all(|w| (w[1] - w[0] - 50.0).abs() < 1e-9));
    }

    #[test]
    fn a_box_plot_draws_one_box_per_entry_and_escapes_names() {
        let d = Distribution::of([1.0, 2.0, 3.0, 4.0]);
        let groups = vec![(
            "a<b".to_string(),
            vec![
                BoxEntry {
                    series: "paper".into(),
                    dist: d,
                    reference: false,
                },
                BoxEntry {
                    series: "ref".into(),
                    dist: d,
                    reference: true,
                },
            ],
        )];
        let svg = box_plot("t", "s", &groups);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
        assert!(svg.contains("a&lt;b") && !svg.contains("a<b"));
        assert_eq!(svg.matches("fill-opacity=\"0.25\"").count(), 1);
        assert_eq!(svg.matches("stroke-dasharray=\"4 2\"").count(), 1);
    }
}
