//! The three nav2 maps (worlds/maps, copied from shared/maps) load as static geometry, checked against an
//! independent count of occupied pixels, and scenarios can be generated on them.

use navrl_sim::rosmap::{Cell, OccupancyMap};
use navrl_sim::scenario::generator::{generate_on, GenConfig};
use navrl_sim::scenario::WorldFile;
use navrl_sim::Split;
use std::path::{Path, PathBuf};

fn maps_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../worlds/maps")
}

/// Counts pixels by reading the PGM bytes directly (P5, 8-bit), applying the
/// trinary rule with the YAML's thresholds: an independent check of the loader.
fn independent_counts(yaml: &Path) -> (usize, usize, f32) {
    let text = std::fs::read_to_string(yaml).unwrap();
    let field = |k: &str| -> String { text.lines().find(|l| l.starts_with(k)).unwrap().split(':').nth(1).unwrap().trim().to_string() };
    let occ: f64 = field("occupied_thresh").parse().unwrap();
    let free: f64 = field("free_thresh").parse().unwrap();
    let res: f32 = field("resolution").parse().unwrap();
    let img = yaml.parent().unwrap().join(field("image"));
    let bytes = std::fs::read(img).unwrap();
    // Header: P5, width, height, maxval, then one whitespace byte.
    let mut fields = vec![];
    let mut i = 0;
    while fields.len() < 4 {
        while bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        if bytes[i] == b'#' {
            while bytes[i] != b'\n' {
                i += 1;
            }
            continue;
        }
        let s = i;
        while !bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[s..i]).to_string());
    }
    let (w, h): (usize, usize) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    let px = &bytes[i + 1..i + 1 + w * h];
    let (mut occupied, mut unknown) = (0, 0);
    for &x in px {
        let p = (255.0 - x as f64) / 255.0;
        if p > occ {
            occupied += 1;
        } else if p >= free {
            unknown += 1;
        }
    }
    (occupied, unknown, res)
}

#[test]
fn shipped_maps_load_with_exact_occupancy() {
    for name in ["depot", "warehouse", "tb3_sandbox"] {
        let yaml = maps_dir().join(format!("{name}.yaml"));
        let m = OccupancyMap::load(&yaml).unwrap_or_else(|e| panic!("{name}: {e}"));
        let (occ, unk, res) = independent_counts(&yaml);
        assert_eq!(m.count(Cell::Occupied), occ, "{name}: occupied pixels");
        assert_eq!(m.count(Cell::Unknown), unk, "{name}: unknown pixels");
        // The merged boxes cover exactly the occupied pixels, with far fewer shapes.
        let rects = m.rectangles(|c| c == Cell::Occupied);
        let area: usize = rects.iter().map(|r| r.2 * r.3).sum();
        assert_eq!(area, occ, "{name}: merged area");
        // Thin, speckled or diagonal walls (depot, tb3_sandbox's hexagon) merge least: 4 to 4.5 pixels per box.
        assert!(rects.len() * 3 < occ.max(3), "{name}: {} boxes for {} pixels", rects.len(), occ);
        let obstacles = m.obstacles(false);
        let a: f32 = obstacles.iter().map(|o| o.aabb.size().x * o.aabb.size().y).sum();
        assert!((a / (res * res) - occ as f32).abs() < 1.0 + occ as f32 * 1e-3, "{name}: obstacle area {a}");
    }
}

#[test]
fn scenarios_generate_on_every_map() {
    for name in ["depot", "warehouse", "tb3_sandbox"] {
        let wf = WorldFile::parse(&format!("name: {name}\nwalls: false\nstart: [0, 0]\ngoals: [[0, 0]]\nstatics:\n  - {{type: map, file: {name}.yaml}}\n"), name).unwrap();
        // tb3_sandbox's free space is a hexagon of a few metres with a grid of pillars:
        // shorter legs, and targets between the pillars.
        let (min_leg, target_clearance) = if name == "tb3_sandbox" { (1.0, 0.15) } else { (5.0, 0.5) };
        let cfg = GenConfig { targets: 4, leg_length: [min_leg, 25.0], dynamic_units: 3, target_clearance, ..GenConfig::default() };
        let sc = generate_on(&wf, &maps_dir(), &cfg, Split::Test, 0).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(sc.legs.len(), 4);
        for l in &sc.legs {
            assert!(l.shortest >= min_leg - 0.5 && l.guide.length() > 0.0, "{name}: leg {l:?}");
            assert!(!sc.world.disc_collides(l.goal, sc.robot.radius));
        }
        // The simulator runs on it, lidar and all.
        let mut env = navrl_sim::Env::new(std::sync::Arc::new(sc), Default::default());
        for _ in 0..50 {
            env.step([0.5, 0.1]);
        }
        assert!(env.sensors().scan.ranges.iter().any(|r| r.is_finite()));
    }
}

#[test]
fn bad_map_files_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, body: &[u8]| std::fs::write(dir.path().join(name), body).unwrap();
    write("ok.pgm", b"P5 2 2 255\n\x00\xff\xff\x00");
    let cases = [
        ("image: ok.pgm\nresolution: -1\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "resolution"),
        ("image: ok.pgm\nresolution: 0.05\norigin: [0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "origin"),
        ("image: ok.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 1.5\nfree_thresh: 0.2\n", "occupied_thresh"),
        ("image: ok.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\nmode: fuzzy\n", "mode"),
        ("image: ok.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\nnegate: 3\n", "negate"),
        ("image: missing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n", "missing.pgm"),
        ("image: [unclosed\n", "bad.yaml"),
    ];
    for (k, (yaml, want)) in cases.iter().enumerate() {
        let p = dir.path().join(if *want == "bad.yaml" { "bad.yaml".to_string() } else { format!("m{k}.yaml") });
        std::fs::write(&p, yaml).unwrap();
        let e = OccupancyMap::load(&p).unwrap_err().to_string();
        assert!(e.contains(want), "expected `{want}` in: {e}");
    }
    write("trunc.pgm", b"P5 4 4 255\n\x00\x00");
    std::fs::write(dir.path().join("t.yaml"), "image: trunc.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.2\n").unwrap();
    let e = OccupancyMap::load(&dir.path().join("t.yaml")).unwrap_err().to_string();
    assert!(e.contains("trunc.pgm") && e.contains("truncated"), "{e}");
}
