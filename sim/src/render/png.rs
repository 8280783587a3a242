//! SVG to PNG. The font is bundled so that text renders the same on every machine
//! (DejaVu Sans, under its own free licence: `sim/assets/fonts/DejaVu-LICENSE.txt`).

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Rasterises an SVG document; `scale` multiplies its pixel size.
pub fn svg_to_png(svg: &str, scale: f32) -> Result<Vec<u8>, String> {
    raster(svg, scale)?.encode_png().map_err(|e| format!("png: {e}"))
}

/// Rasterises an SVG document to (width, height, RGBA bytes); opaque where the
/// document paints a background, so premultiplication does not matter there.
pub fn svg_to_rgba(svg: &str, scale: f32) -> Result<(u32, u32, Vec<u8>), String> {
    let p = raster(svg, scale)?;
    Ok((p.width(), p.height(), p.take()))
}

fn raster(svg: &str, scale: f32) -> Result<resvg::tiny_skia::Pixmap, String> {
    let mut opt = resvg::usvg::Options::default();
    opt.fontdb_mut().load_font_data(FONT.to_vec());
    opt.font_family = "DejaVu Sans".into();
    let tree = resvg::usvg::Tree::from_str(svg, &opt).map_err(|e| format!("svg: {e}"))?;
    let size = tree.size().to_int_size().scale_by(scale).ok_or("svg: empty size")?;
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).ok_or("svg: image too large")?;
    resvg::render(&tree, resvg::tiny_skia::Transform::from_scale(scale, scale), &mut pixmap.as_mut());
    Ok(pixmap)
}
