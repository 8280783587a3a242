//! ROS `map_server` maps: a YAML file naming a PGM image.
//!
//! Pixel value x gives the occupancy probability p = (255 - x) / 255, or x / 255 when
//! `negate` is 1. Modes, as in nav2's `map_io`:
//! - `trinary` (default): p > occupied_thresh is occupied, p < free_thresh free, else unknown;
//! - `scale`: the same thresholds (values between are scaled, not classified as occupied);
//! - `raw`: the pixel value is the occupancy in percent: 0..=100, anything above is unknown;
//!   a cell is occupied when it reaches `occupied_thresh * 100`.
//!
//! Occupied cells (and, by default, unknown ones) are merged into few axis-aligned
//! boxes, greedily grown into maximal rectangles, so that ray casts stay fast.

use crate::error::{Result, SimError};
use crate::geom::{Obstacle, Rect, Vec2};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Fields of a map_server YAML file.
#[derive(Clone, Debug, Deserialize)]
pub struct MapYaml {
    pub image: String,
    pub resolution: f32,
    pub origin: Vec<f32>,
    #[serde(default)]
    pub negate: NegateFlag,
    pub occupied_thresh: f32,
    pub free_thresh: f32,
    #[serde(default)]
    pub mode: Option<String>,
}

/// `negate` is written as 0/1 in most maps and as a boolean in some.
#[derive(Clone, Copy, Debug, Default, Deserialize)]
#[serde(untagged)]
pub enum NegateFlag {
    #[default]
    Zero,
    Int(i64),
    Bool(bool),
}

impl NegateFlag {
    fn value(self) -> Option<bool> {
        match self {
            NegateFlag::Zero => Some(false),
            NegateFlag::Int(0) => Some(false),
            NegateFlag::Int(1) => Some(true),
            NegateFlag::Int(_) => None,
            NegateFlag::Bool(b) => Some(b),
        }
    }
}

/// Occupancy of one cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cell {
    Free,
    Occupied,
    Unknown,
}

/// A loaded map: classified cells plus placement.
#[derive(Clone, Debug)]
pub struct OccupancyMap {
    pub width: usize,
    pub height: usize,
    pub resolution: f32,
    /// World position of the lower-left corner of the lower-left pixel, and yaw.
    pub origin: [f32; 3],
    /// Row-major from the top image row (as stored in the PGM).
    pub cells: Vec<Cell>,
}

impl OccupancyMap {
    /// Loads a map YAML and its image.
    pub fn load(yaml_path: &Path) -> Result<OccupancyMap> {
        let name = yaml_path.display().to_string();
        let text = crate::error::read_text(yaml_path, crate::error::MAX_YAML)?;
        let y: MapYaml = serde_yaml_ng::from_str(&text).map_err(|e| SimError::Parse { path: name.clone(), reason: e.to_string() })?;
        if !(y.resolution.is_finite() && y.resolution > 0.0) {
            return Err(SimError::invalid(&name, "resolution", format!("must be a positive number, got {}", y.resolution)));
        }
        if y.origin.len() != 3 || y.origin.iter().any(|v| !v.is_finite()) {
            return Err(SimError::invalid(&name, "origin", "must be three finite numbers [x, y, yaw]"));
        }
        for (field, v) in [("occupied_thresh", y.occupied_thresh), ("free_thresh", y.free_thresh)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(SimError::invalid(&name, field, format!("must lie in [0, 1], got {v}")));
            }
        }
        if y.free_thresh > y.occupied_thresh {
            return Err(SimError::invalid(&name, "free_thresh", "must not exceed occupied_thresh"));
        }
        let negate = y.negate.value().ok_or_else(|| SimError::invalid(&name, "negate", "must be 0 or 1"))?;
        let mode = y.mode.as_deref().unwrap_or("trinary");
        if !matches!(mode, "trinary" | "scale" | "raw") {
            return Err(SimError::invalid(&name, "mode", format!("unknown mode `{mode}` (trinary, scale or raw)")));
        }
        let img_path: PathBuf = yaml_path.parent().unwrap_or(Path::new(".")).join(&y.image);
        let img = Pgm::load(&img_path)?;
        let cells = img.pixels.iter().map(|&px| classify(px, img.maxval, negate, mode, y.occupied_thresh, y.free_thresh)).collect();
        Ok(OccupancyMap {
            width: img.width,
            height: img.height,
            resolution: y.resolution,
            origin: [y.origin[0], y.origin[1], y.origin[2]],
            cells,
        })
    }

    pub fn cell(&self, col: usize, row: usize) -> Cell {
        self.cells[row * self.width + col]
    }

    pub fn count(&self, c: Cell) -> usize {
        self.cells.iter().filter(|&&x| x == c).count()
    }

    /// World-frame bounds of the map (axis-aligned hull when the yaw is non-zero).
    pub fn bounds(&self) -> Rect {
        let (w, h) = (self.width as f32 * self.resolution, self.height as f32 * self.resolution);
        let corners = [Vec2::ZERO, Vec2::new(w, 0.0), Vec2::new(w, h), Vec2::new(0.0, h)].map(|c| self.to_world(c));
        let min = corners.iter().fold(Vec2::splat(f32::INFINITY), |a, b| a.min(*b));
        let max = corners.iter().fold(Vec2::splat(f32::NEG_INFINITY), |a, b| a.max(*b));
        Rect::new(min, max)
    }

    /// Map-frame point (metres from the lower-left corner) to world frame.
    fn to_world(&self, p: Vec2) -> Vec2 {
        let (s, c) = self.origin[2].sin_cos();
        Vec2::new(self.origin[0] + c * p.x - s * p.y, self.origin[1] + s * p.x + c * p.y)
    }

    /// Greedy maximal rectangles over the cells `solid` accepts, in cell units:
    /// (col, row-from-top, width, height).
    pub fn rectangles(&self, solid: impl Fn(Cell) -> bool) -> Vec<(usize, usize, usize, usize)> {
        let (w, h) = (self.width, self.height);
        let mut used = vec![false; w * h];
        let mut out = Vec::new();
        for r in 0..h {
            let mut c = 0;
            while c < w {
                let i = r * w + c;
                if used[i] || !solid(self.cells[i]) {
                    c += 1;
                    continue;
                }
                let mut cw = 1;
                while c + cw < w && !used[i + cw] && solid(self.cells[i + cw]) {
                    cw += 1;
                }
                let mut ch = 1;
                'grow: while r + ch < h {
                    let row = (r + ch) * w;
                    for k in c..c + cw {
                        if used[row + k] || !solid(self.cells[row + k]) {
                            break 'grow;
                        }
                    }
                    ch += 1;
                }
                for rr in r..r + ch {
                    used[rr * w + c..rr * w + c + cw].iter_mut().for_each(|u| *u = true);
                }
                out.push((c, r, cw, ch));
                c += cw;
            }
        }
        out
    }

    /// Static obstacles: one box per merged rectangle.
    pub fn obstacles(&self, unknown_is_obstacle: bool) -> Vec<Obstacle> {
        let solid = |c: Cell| c == Cell::Occupied || (unknown_is_obstacle && c == Cell::Unknown);
        let res = self.resolution;
        self.rectangles(solid)
            .into_iter()
            .map(|(c, r, cw, ch)| {
                // Image rows run top-down; map y runs bottom-up.
                let x0 = c as f32 * res;
                let y0 = (self.height - r - ch) as f32 * res;
                let center = self.to_world(Vec2::new(x0 + 0.5 * cw as f32 * res, y0 + 0.5 * ch as f32 * res));
                Obstacle::rect(center, Vec2::new(cw as f32 * res, ch as f32 * res), self.origin[2])
            })
            .collect()
    }
}

fn classify(px: u16, maxval: u16, negate: bool, mode: &str, occ: f32, free: f32) -> Cell {
    if mode == "raw" {
        let v = px as f32;
        return if v > 100.0 {
            Cell::Unknown
        } else if v >= occ * 100.0 {
            Cell::Occupied
        } else {
            Cell::Free
        };
    }
    let x = px as f32 / maxval as f32;
    let p = if negate { x } else { 1.0 - x };
    if p > occ {
        Cell::Occupied
    } else if p < free {
        Cell::Free
    } else {
        Cell::Unknown
    }
}

/// A greyscale PGM image (P5 binary or P2 ASCII; 8 or 16 bit).
#[derive(Clone, Debug)]
pub struct Pgm {
    pub width: usize,
    pub height: usize,
    pub maxval: u16,
    pub pixels: Vec<u16>,
}

impl Pgm {
    pub fn load(path: &Path) -> Result<Pgm> {
        let bytes = crate::error::read_bounded(path, crate::error::MAX_IMAGE)?;
        Pgm::parse(&bytes).map_err(|reason| SimError::Parse { path: path.display().to_string(), reason })
    }

    pub fn parse(bytes: &[u8]) -> std::result::Result<Pgm, String> {
        let mut pos = 0;
        let magic = header_token(bytes, &mut pos).ok_or("empty file, expected a PGM header")?;
        let binary = match magic.as_str() {
            "P5" => true,
            "P2" => false,
            m => return Err(format!("not a greyscale PGM (magic `{m}`, expected P5 or P2)")),
        };
        let mut num = |what: &str| -> std::result::Result<usize, String> {
            header_token(bytes, &mut pos)
                .ok_or(format!("header ends before the {what}"))?
                .parse::<usize>()
                .map_err(|_| format!("header {what} is not a number"))
        };
        let (width, height, maxval) = (num("width")?, num("height")?, num("maxval")?);
        if width == 0 || height == 0 || width > 1 << 15 || height > 1 << 15 {
            return Err(format!("image size {width} x {height} is out of range"));
        }
        if maxval == 0 || maxval > 65535 {
            return Err(format!("maxval {maxval} is out of range"));
        }
        let n = width * height;
        let pixels = if binary {
            pos += 1; // the single whitespace after maxval
            let bpp = if maxval > 255 { 2 } else { 1 };
            let data = bytes.get(pos..).unwrap_or(&[]);
            if data.len() < n * bpp {
                return Err(format!("truncated: {} pixel bytes, expected {}", data.len(), n * bpp));
            }
            if bpp == 1 {
                data[..n].iter().map(|&b| b as u16).collect()
            } else {
                data[..2 * n].chunks_exact(2).map(|c| u16::from_be_bytes([c[0], c[1]])).collect()
            }
        } else {
            // Each ASCII pixel takes two bytes at least: the header cannot reserve more.
            let mut px = Vec::with_capacity(n.min(bytes.len() / 2));
            for _ in 0..n {
                let t = header_token(bytes, &mut pos).ok_or("truncated ASCII pixel data")?;
                px.push(t.parse::<u16>().map_err(|_| format!("pixel `{t}` is not a number"))?);
            }
            px
        };
        if let Some(bad) = pixels.iter().find(|&&p| p as usize > maxval) {
            return Err(format!("pixel value {bad} exceeds maxval {maxval}"));
        }
        Ok(Pgm { width, height, maxval: maxval as u16, pixels })
    }
}

/// Next whitespace-separated token, skipping `#` comments.
fn header_token(b: &[u8], pos: &mut usize) -> Option<String> {
    loop {
        while *pos < b.len() && b[*pos].is_ascii_whitespace() {
            *pos += 1;
        }
        if *pos < b.len() && b[*pos] == b'#' {
            while *pos < b.len() && b[*pos] != b'\n' {
                *pos += 1;
            }
            continue;
        }
        break;
    }
    let start = *pos;
    while *pos < b.len() && !b[*pos].is_ascii_whitespace() {
        *pos += 1;
    }
    (*pos > start).then(|| String::from_utf8_lossy(&b[start..*pos]).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_ascii_and_binary() {
        let a = Pgm::parse(b"P2\n# c\n3 2\n255\n0 128 255\n255 255 0\n").unwrap();
        assert_eq!((a.width, a.height, a.pixels[1]), (3, 2, 128));
        let mut b = b"P5 2 1 255\n".to_vec();
        b.extend([7u8, 9]);
        assert_eq!(Pgm::parse(&b).unwrap().pixels, vec![7, 9]);
    }

    #[test]
    fn rejects_bad_images() {
        assert!(Pgm::parse(b"P6 1 1 255\n\x00\x00\x00").unwrap_err().contains("magic"));
        assert!(Pgm::parse(b"P5 4 4 255\n\x00").unwrap_err().contains("truncated"));
        assert!(Pgm::parse(b"P5 4").unwrap_err().contains("header"));
        assert!(Pgm::parse(b"P2 1 1 10\n11\n").unwrap_err().contains("exceeds"));
    }

    #[test]
    fn rectangles_cover_exactly_the_solid_cells() {
        let cells: Vec<Cell> = "##..#.\n##..#.\n.....#\n###..#"
            .lines()
            .flat_map(|l| l.chars().map(|c| if c == '#' { Cell::Occupied } else { Cell::Free }).collect::<Vec<_>>())
            .collect();
        let m = OccupancyMap { width: 6, height: 4, resolution: 1.0, origin: [0.0; 3], cells };
        let rects = m.rectangles(|c| c == Cell::Occupied);
        let mut cover = vec![0; 24];
        for (c, r, w, h) in &rects {
            for rr in *r..r + h {
                for cc in *c..c + w {
                    cover[rr * 6 + cc] += 1;
                }
            }
        }
        for (i, n) in cover.iter().enumerate() {
            assert_eq!(*n, (m.cells[i] == Cell::Occupied) as i32, "cell {i}");
        }
        assert!(rects.len() <= 5);
    }
}
