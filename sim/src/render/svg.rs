//! A minimal SVG writer. Coordinates given to the `world_*` methods are metres, with
//! y up; the writer flips them into SVG's y-down pixels.

use crate::geom::{Rect, Vec2};
use std::fmt::Write;

pub struct Svg {
    pub width: f32,
    pub height: f32,
    body: String,
    /// World-to-pixel: p_px = (p - origin) * scale, y flipped, plus a margin.
    origin: Vec2,
    scale: f32,
    margin: f32,
    top: f32,
}

impl Svg {
    /// A canvas that fits `world` into `width` pixels, with room for a title above.
    pub fn for_world(world: Rect, width: f32, top: f32) -> Svg {
        let margin = 20.0;
        let scale = (width - 2.0 * margin) / world.size().x.max(1e-3);
        let height = world.size().y * scale + 2.0 * margin + top;
        Svg { width, height, body: String::new(), origin: world.min, scale, margin, top }
    }

    /// A plain pixel canvas.
    pub fn pixels(width: f32, height: f32) -> Svg {
        Svg { width, height, body: String::new(), origin: Vec2::ZERO, scale: 1.0, margin: 0.0, top: 0.0 }
    }

    pub fn px(&self, p: Vec2) -> (f32, f32) {
        let x = self.margin + (p.x - self.origin.x) * self.scale;
        let y = self.height - self.margin - (p.y - self.origin.y) * self.scale;
        (x, y)
    }

    pub fn scale(&self) -> f32 {
        self.scale
    }

    pub fn top(&self) -> f32 {
        self.top
    }

    pub fn raw(&mut self, s: &str) {
        self.body.push_str(s);
        self.body.push('\n');
    }

    pub fn line(&mut self, a: (f32, f32), b: (f32, f32), stroke: &str, width: f32, extra: &str) {
        let _ = writeln!(self.body, r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{stroke}" stroke-width="{width}" {extra}/>"#, a.0, a.1, b.0, b.1);
    }

    pub fn polyline(&mut self, pts: &[(f32, f32)], stroke: &str, width: f32, extra: &str) {
        if pts.len() < 2 {
            return;
        }
        let mut d = String::with_capacity(pts.len() * 14);
        for (x, y) in pts {
            let _ = write!(d, "{x:.1},{y:.1} ");
        }
        let _ = writeln!(self.body, r#"<polyline points="{d}" fill="none" stroke="{stroke}" stroke-width="{width}" stroke-linejoin="round" stroke-linecap="round" {extra}/>"#);
    }

    pub fn polygon(&mut self, pts: &[(f32, f32)], fill: &str, stroke: &str, extra: &str) {
        let mut d = String::new();
        for (x, y) in pts {
            let _ = write!(d, "{x:.1},{y:.1} ");
        }
        let _ = writeln!(self.body, r#"<polygon points="{d}" fill="{fill}" stroke="{stroke}" {extra}/>"#);
    }

    pub fn circle(&mut self, c: (f32, f32), r: f32, fill: &str, stroke: &str, extra: &str) {
        let _ = writeln!(self.body, r#"<circle cx="{:.1}" cy="{:.1}" r="{:.1}" fill="{fill}" stroke="{stroke}" {extra}/>"#, c.0, c.1, r);
    }

    pub fn rect(&mut self, x: f32, y: f32, w: f32, h: f32, fill: &str, stroke: &str) {
        let _ = writeln!(self.body, r#"<rect x="{x:.1}" y="{y:.1}" width="{w:.1}" height="{h:.1}" fill="{fill}" stroke="{stroke}"/>"#);
    }

    pub fn text(&mut self, p: (f32, f32), size: f32, anchor: &str, fill: &str, s: &str) {
        let s = s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
        let _ = writeln!(self.body, r#"<text x="{:.1}" y="{:.1}" font-family="DejaVu Sans" font-size="{size}" text-anchor="{anchor}" fill="{fill}">{s}</text>"#, p.0, p.1);
    }

    pub fn finish(self) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.0} {h:.0}\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n{}</svg>\n",
            self.body,
            w = self.width,
            h = self.height
        )
    }
}
