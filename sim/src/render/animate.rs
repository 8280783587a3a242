//! An episode as an animated GIF: the map, the guide path, the moving units, the
//! robot's trail, its lidar rays and the carrot it is steering to, with time and
//! speed written over it.
//!
//! GIF through the `gif` crate (image-rs): it plays everywhere, a browser and a GitHub
//! page included, and no maintained pure-Rust MP4 encoder exists. One 255-colour
//! palette (NeuQuant, `color_quant`) learnt from the first frame; each later frame
//! writes only the box that changed, with unchanged pixels transparent.

use super::episode::{draw_mover, draw_robot, draw_statics};
use super::svg::Svg;
use crate::env::Recording;
use crate::geom::Vec2;
use crate::scenario::Scenario;

/// Frames at most, whatever the episode's length (longer ones are played faster).
pub const MAX_FRAMES: usize = 200;
/// Frames per second of the animation.
pub const FPS: f32 = 10.0;
/// Every `RAY_STRIDE`-th beam is drawn.
const RAY_STRIDE: usize = 4;
/// Output width in pixels.
const WIDTH: f32 = 560.0;

/// The GIF of an episode recorded with `EnvConfig::record`. `period` is the control
/// period (s) of the recording.
pub fn animate_episode(sc: &Scenario, guide: &[Vec2], rec: &Recording, period: f32, title: &str) -> Result<Vec<u8>, String> {
    let steps = rec.robot.len();
    if steps == 0 {
        return Err("animation: the recording is empty".into());
    }
    let period = if period.is_finite() && period > 0.0 { period } else { 0.1 };
    // Real time when it fits, else faster: `stride` steps a frame.
    let real_time = ((1.0 / FPS) / period).round().max(1.0) as usize;
    let stride = real_time.max(steps.div_ceil(MAX_FRAMES));
    let speedup = stride as f32 * period * FPS;
    let last = steps - 1;
    let indices: Vec<usize> = (0..last).step_by(stride).chain(std::iter::once(last)).collect();
    let gif_err = |e: gif::EncodingError| format!("gif: {e}");
    let mut enc: Option<(gif::Encoder<Vec<u8>>, color_quant::NeuQuant, Vec<u8>)> = None;
    let mut w = 0u16;
    for &i in &indices {
        let svg = frame(sc, guide, rec, i, period, speedup, title);
        let (fw, fh, rgba) = super::png::svg_to_rgba(&svg, 1.0)?;
        let (fw, fh) = (u16::try_from(fw).map_err(|_| "animation: frame too wide")?, u16::try_from(fh).map_err(|_| "animation: frame too tall")?);
        let delay = if i == last { 200 } else { (100.0 / FPS) as u16 };
        match enc.as_mut() {
            None => {
                // One palette for all frames, learnt from the first, middle and last
                // (the first has no rays yet): then a pixel that did not change can be
                // left transparent, and only the changed box is written (most of a
                // frame is the map, which never changes).
                let mut sample = rgba.clone();
                for j in [last / 2, last] {
                    sample.extend(super::png::svg_to_rgba(&frame(sc, guide, rec, j, period, speedup, title), 1.0)?.2);
                }
                let nq = color_quant::NeuQuant::new(10, 255, &sample);
                let mut palette = nq.color_map_rgb();
                palette.extend_from_slice(&[0, 0, 0]);
                let idx: Vec<u8> = rgba.chunks_exact(4).map(|p| nq.index_of(p) as u8).collect();
                let mut e = gif::Encoder::new(Vec::new(), fw, fh, &palette).map_err(gif_err)?;
                e.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
                let mut f = gif::Frame::from_indexed_pixels(fw, fh, idx.clone(), None);
                f.delay = delay;
                e.write_frame(&f).map_err(gif_err)?;
                w = fw;
                enc = Some((e, nq, idx));
            }
            Some((e, nq, prev)) => {
                let idx: Vec<u8> = rgba.chunks_exact(4).map(|p| nq.index_of(p) as u8).collect();
                if idx.len() != prev.len() {
                    return Err("animation: frames of different sizes".into());
                }
                let changed = |k: usize| idx[k] != prev[k];
                let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
                for k in (0..idx.len()).filter(|k| changed(*k)) {
                    let (x, y) = (k % w as usize, k / w as usize);
                    (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                }
                if x0 == usize::MAX {
                    (x0, y0, x1, y1) = (0, 0, 0, 0);
                }
                let mut sub = Vec::with_capacity((x1 - x0 + 1) * (y1 - y0 + 1));
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        let k = y * w as usize + x;
                        sub.push(if changed(k) { idx[k] } else { TRANSPARENT });
                    }
                }
                let mut f = gif::Frame::from_indexed_pixels((x1 - x0 + 1) as u16, (y1 - y0 + 1) as u16, sub, Some(TRANSPARENT));
                (f.left, f.top, f.delay, f.dispose) = (x0 as u16, y0 as u16, delay, gif::DisposalMethod::Keep);
                e.write_frame(&f).map_err(gif_err)?;
                *prev = idx;
            }
        }
    }
    enc.ok_or("animation: no frame")?.0.into_inner().map_err(|e| format!("gif: {e}"))
}

/// The palette slot left for "unchanged since the last frame".
const TRANSPARENT: u8 = 255;

/// The SVG of step `i`.
fn frame(sc: &Scenario, guide: &[Vec2], rec: &Recording, i: usize, period: f32, speedup: f32, title: &str) -> String {
    let mut svg = Svg::for_world(sc.world.bounds, WIDTH, 44.0);
    svg.rect(0.0, 0.0, svg.width, svg.height, "white", "none");
    draw_statics(&mut svg, sc, guide);
    let s = rec.robot[i];
    let p = Vec2::new(s.x, s.y);
    // Lidar rays: the scan taken after step i - 1 is what the robot sees at i.
    if let Some(scan) = i.checked_sub(1).and_then(|j| rec.scans.get(j)) {
        let c = svg.px(p);
        for (b, r) in scan.ranges.iter().enumerate().step_by(RAY_STRIDE) {
            let r = if r.is_finite() { r.min(scan.range_max) } else { scan.range_max };
            let a = s.theta + scan.angle_min + b as f32 * scan.angle_increment;
            let end = svg.px(p + Vec2::new(a.cos(), a.sin()) * r);
            let hit = r < scan.range_max - 1e-3;
            svg.line(c, end, if hit { "#e57373" } else { "#ffcdd2" }, 1.0, r#"stroke-opacity="0.7""#);
        }
    }
    for (k, trail) in rec.movers.iter().enumerate() {
        draw_mover(&mut svg, sc, k, &trail[..(i + 1).min(trail.len())]);
    }
    let path: Vec<(f32, f32)> = rec.robot[..=i].iter().map(|s| svg.px(Vec2::new(s.x, s.y))).collect();
    svg.polyline(&path, "#1565c0", 2.0, r#"stroke-opacity="0.6""#);
    if let Some(c) = i.checked_sub(1).and_then(|j| rec.carrots.get(j)) {
        let (x, y) = svg.px(*c);
        svg.polygon(&[(x, y - 6.0), (x + 6.0, y), (x, y + 6.0), (x - 6.0, y)], "#43a047", "white", "");
    }
    draw_robot(&mut svg, sc, &s);
    if i + 1 == rec.robot.len() {
        if let Some(c) = rec.collision {
            let (x, y) = svg.px(c);
            svg.line((x - 9.0, y - 9.0), (x + 9.0, y + 9.0), "#d50000", 4.0, "");
            svg.line((x - 9.0, y + 9.0), (x + 9.0, y - 9.0), "#d50000", 4.0, "");
        }
    }
    svg.text((14.0, 20.0), 14.0, "start", "#212121", title);
    let fast = if speedup > 1.05 { format!("  (x{speedup:.1})") } else { String::new() };
    svg.text((14.0, 38.0), 12.0, "start", "#455a64", &format!("t {:5.1} s   v {:+.2} m/s   w {:+.2} rad/s{fast}", i as f32 * period, s.v, s.w));
    svg.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::Dwa;
    use crate::env::{Env, EnvConfig};

    #[test]
    fn an_episode_becomes_a_looping_gif_of_bounded_size() {
        let sc = std::sync::Arc::new(crate::scenario::generate(crate::Split::Test, 0).unwrap());
        let mut env = Env::new(sc.clone(), EnvConfig { record: true, ..EnvConfig::default() });
        let m = crate::eval::run_episode(&mut env, &mut Dwa::default(), 0, 1);
        let rec = env.recording().unwrap();
        assert_eq!(rec.scans.len() + 1, rec.robot.len());
        assert_eq!(rec.carrots.len() + 1, rec.robot.len());
        let gif = animate_episode(&sc, &sc.legs[0].guide.points, rec, sc.control_period, "dwa").unwrap();
        let mut d = gif::DecodeOptions::new().read_info(&gif[..]).unwrap();
        let mut frames = 0;
        while d.read_next_frame().unwrap().is_some() {
            frames += 1;
        }
        let expected = (m.steps as usize + 1).div_ceil(((0.1 / sc.control_period).round().max(1.0) as usize).max((m.steps as usize + 1).div_ceil(MAX_FRAMES)));
        assert!(frames >= 2 && frames <= MAX_FRAMES + 1 && frames.abs_diff(expected) <= 1, "{frames} frames for {} steps", m.steps);
        assert!(gif.len() < 8 << 20, "{} bytes", gif.len());
    }
}
