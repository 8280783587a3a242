//! Line charts, for learning curves.

use super::svg::Svg;

/// One line of a chart.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub colour: String,
}

const PALETTE: [&str; 6] = ["#1565c0", "#ef6c00", "#2e7d32", "#6a1b9a", "#c62828", "#00838f"];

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

/// An SVG line chart. `y_range` fixes the y axis (e.g. 0..1 for rates).
pub fn line_chart(title: &str, x_label: &str, y_label: &str, series: &[Series], y_range: Option<(f64, f64)>) -> String {
    let (w, h) = (760.0f32, 440.0f32);
    let (l, r, t, b) = (74.0f32, 24.0f32, 44.0f32, 58.0f32);
    let mut svg = Svg::pixels(w, h);
    let all = || series.iter().flat_map(|s| s.points.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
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
    svg.raw(&format!(
        r##"<text x="18" y="{:.1}" font-family="DejaVu Sans" font-size="12.5" text-anchor="middle" fill="#424242" transform="rotate(-90 18 {:.1})">{}</text>"##,
        (t + h - b) / 2.0,
        (t + h - b) / 2.0,
        y_label
    ));
    svg.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chart_renders_to_png() {
        let s = Series { name: "success".into(), points: (0..50).map(|i| (i as f64 * 1000.0, (i as f64 / 50.0).sqrt())).collect(), colour: palette(0) };
        let svg = line_chart("Success rate", "env steps", "rate", &[s], Some((0.0, 1.0)));
        assert!(svg.contains("<polyline"));
        let png = crate::render::svg_to_png(&svg, 1.0).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
