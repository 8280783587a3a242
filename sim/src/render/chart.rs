//! Line charts (learning curves, with a band for the spread over seeds) and bar
//! charts (a metric per row, with its standard deviation).

use super::svg::Svg;

/// One line of a chart.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub colour: String,
    /// (x, low, high): a shaded band behind the line (empty: none).
    pub band: Vec<(f64, f64, f64)>,
}

// Ten distinguishable colours (Tableau 10): an experiment has up to ten rows.
const PALETTE: [&str; 10] = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];

pub fn palette(i: usize) -> String {
    PALETTE[i % PALETTE.len()].to_string()
}

/// Picks about `n` round tick values covering [lo, hi].
fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = vec![];
    while t <= hi + 1e-9 * span {
        out.push(t);
        t += step;
    }
    out
}

fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if a >= 1e3 {
        format!("{:.0}k", v / 1e3)
    } else if a >= 10.0 || v == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// The y axis's label, rotated, centred at height `y`.
fn y_axis_label(svg: &mut Svg, y: f32, label: &str) {
    svg.raw(&format!(r##"<text x="18" y="{y:.1}" font-family="DejaVu Sans" font-size="12.5" text-anchor="middle" fill="#424242" transform="rotate(-90 18 {y:.1})">{label}</text>"##));
}

/// An SVG line chart. `y_range` fixes the y axis (e.g. 0..1 for rates).
pub fn line_chart(title: &str, x_label: &str, y_label: &str, series: &[Series], y_range: Option<(f64, f64)>) -> String {
    let (w, h) = (760.0f32, 440.0f32);
    let (l, r, t, b) = (74.0f32, 24.0f32, 44.0f32, 58.0f32);
    let mut svg = Svg::pixels(w, h);
    let band_pts: Vec<(f64, f64)> = series.iter().flat_map(|s| s.band.iter().flat_map(|b| [(b.0, b.1), (b.0, b.2)])).collect();
    let all = || series.iter().flat_map(|s| s.points.iter()).chain(band_pts.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (mut y0, mut y1) = y_range.unwrap_or_else(|| all().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.1), a.1.max(p.1))));
    if !x0.is_finite() {
        (x0, x1) = (0.0, 1.0);
    }
    if !y0.is_finite() {
        (y0, y1) = (0.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        y1 = y0 + 1.0;
    }
    let px = |x: f64| l + ((x - x0) / (x1 - x0)) as f32 * (w - l - r);
    let py = |y: f64| h - b - ((y - y0) / (y1 - y0)) as f32 * (h - t - b);
    svg.rect(l, t, w - l - r, h - t - b, "#fafafa", "#bdbdbd");
    for x in ticks(x0, x1, 6) {
        svg.line((px(x), t), (px(x), h - b), "#e0e0e0", 1.0, "");
        svg.text((px(x), h - b + 18.0), 11.0, "middle", "#424242", &fmt_tick(x));
    }
    for y in ticks(y0, y1, 5) {
        svg.line((l, py(y)), (w - r, py(y)), "#e0e0e0", 1.0, "");
        svg.text((l - 8.0, py(y) + 4.0), 11.0, "end", "#424242", &fmt_tick(y));
    }
    for s in series {
        let ok: Vec<&(f64, f64, f64)> = s.band.iter().filter(|b| b.0.is_finite() && b.1.is_finite() && b.2.is_finite()).collect();
        if ok.len() >= 2 {
            let mut poly: Vec<(f32, f32)> = ok.iter().map(|b| (px(b.0), py(b.2.clamp(y0, y1)))).collect();
            poly.extend(ok.iter().rev().map(|b| (px(b.0), py(b.1.clamp(y0, y1)))));
            svg.polygon(&poly, &s.colour, "none", r#"fill-opacity="0.18""#);
        }
    }
    for s in series {
        let pts: Vec<(f32, f32)> = s.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).map(|p| (px(p.0), py(p.1.clamp(y0, y1)))).collect();
        svg.polyline(&pts, &s.colour, 2.2, "");
        if pts.len() == 1 {
            svg.circle(pts[0], 3.0, &s.colour, "none", "");
        }
    }
    for (i, s) in series.iter().enumerate() {
        let y = t + 16.0 + 16.0 * i as f32;
        svg.line((l + 12.0, y - 4.0), (l + 32.0, y - 4.0), &s.colour, 3.0, "");
        svg.text((l + 38.0, y), 11.5, "start", "#212121", &s.name);
    }
    svg.text((w / 2.0, 26.0), 16.0, "middle", "#212121", title);
    svg.text(((l + w - r) / 2.0, h - 16.0), 12.5, "middle", "#424242", x_label);
    y_axis_label(&mut svg, (t + h - b) / 2.0, y_label);
    svg.finish()
}

/// One group of bars (a row of a table) with a value and its spread per series.
pub struct BarGroup {
    pub name: String,
    /// (mean, std) per series, in the order of `series`.
    pub values: Vec<(f64, f64)>,
}

/// An SVG bar chart: one group per row, one bar per series, whiskers at +-1 std.
pub fn bar_chart(title: &str, y_label: &str, series: &[&str], groups: &[BarGroup]) -> String {
    let (w, h) = (760.0f32, 400.0f32);
    let (l, r, t, b) = (74.0f32, 24.0f32, 44.0f32, 78.0f32);
    let mut svg = Svg::pixels(w, h);
    let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
    let top = groups.iter().flat_map(|g| g.values.iter().map(|(m, s)| finite(*m) + finite(*s))).fold(0.0f64, f64::max);
    let y1 = if top > 0.0 { top * 1.1 } else { 1.0 };
    let py = |y: f64| h - b - (y / y1) as f32 * (h - t - b);
    svg.rect(l, t, w - l - r, h - t - b, "#fafafa", "#bdbdbd");
    for y in ticks(0.0, y1, 5) {
        svg.line((l, py(y)), (w - r, py(y)), "#e0e0e0", 1.0, "");
        svg.text((l - 8.0, py(y) + 4.0), 11.0, "end", "#424242", &fmt_tick(y));
    }
    let gw = (w - l - r) / groups.len().max(1) as f32;
    let bw = (gw * 0.8) / series.len().max(1) as f32;
    for (gi, g) in groups.iter().enumerate() {
        let gx = l + gw * gi as f32 + gw * 0.1;
        for (si, (m, sd)) in g.values.iter().enumerate() {
            let (m, sd) = (finite(*m).max(0.0), finite(*sd));
            let x = gx + bw * si as f32;
            if py(0.0) - py(m) >= 0.5 {
                svg.rect(x + 1.0, py(m), bw - 2.0, py(0.0) - py(m), &palette(si), "none");
            }
            if sd > 0.0 {
                let cx = x + bw / 2.0;
                svg.line((cx, py((m - sd).max(0.0))), (cx, py(m + sd)), "#212121", 1.2, "");
            }
        }
        svg.text((gx + gw * 0.4, h - b + 18.0), 11.0, "middle", "#212121", &g.name);
    }
    for (i, s) in series.iter().enumerate() {
        let x = l + 12.0 + 150.0 * i as f32;
        svg.rect(x, h - 30.0, 12.0, 12.0, &palette(i), "none");
        svg.text((x + 18.0, h - 20.0), 11.5, "start", "#212121", s);
    }
    svg.text((w / 2.0, 26.0), 16.0, "middle", "#212121", title);
    y_axis_label(&mut svg, (t + h - b) / 2.0, y_label);
    svg.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chart_renders_to_png() {
        let s = Series { name: "success".into(), points: (0..50).map(|i| (i as f64 * 1000.0, (i as f64 / 50.0).sqrt())).collect(), colour: palette(0), band: (0..50).map(|i| (i as f64 * 1000.0, 0.0, 0.9)).collect() };
        let svg = line_chart("Success rate", "env steps", "rate", &[s], Some((0.0, 1.0)));
        assert!(svg.contains("<polyline") && svg.contains("<polygon"));
        let bars = bar_chart("Success", "%", &["success"], &[BarGroup { name: "full".into(), values: vec![(90.0, 2.0)] }]);
        assert!(bars.contains("<rect") && crate::render::svg_to_png(&bars, 1.0).is_ok());
        let png = crate::render::svg_to_png(&svg, 1.0).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
