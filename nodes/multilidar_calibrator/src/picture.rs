//! Top-down picture of all sensors' points before and after the calibration (two panels).

use nalgebra::Vector3;

/// Panel size (px).
const PANEL: u32 = 600;
/// Static mode shows this half-width around the vehicle (m).
const STATIC_HALF_WIDTH_M: f64 = 25.0;
/// Colours per sensor index (RGB).
const COLOURS: [[u8; 3]; 6] =
    [[255, 80, 80], [80, 200, 255], [255, 200, 40], [120, 255, 120], [220, 120, 255], [255, 255, 255]];

/// PNG bytes of the two panels (left: initial guess, right: calibrated).
pub fn topdown(
    before: &[(usize, Vector3<f64>)],
    after: &[(usize, Vector3<f64>)],
    static_mode: bool,
) -> Result<Vec<u8>, String> {
    let (cx, cy, half) = if static_mode {
        (0.0, 0.0, STATIC_HALF_WIDTH_M)
    } else {
        // Bounds of the calibrated target points, 10 % margin.
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for (_, p) in after {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if !lo.x.is_finite() {
            return Err("no points".into());
        }
        let half = 0.55 * (hi.x - lo.x).max(hi.y - lo.y).max(1.0);
        (0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), half)
    };
    let w = 2 * PANEL + 10;
    let mut img = image::RgbImage::new(w, PANEL);
    let scale = PANEL as f64 / (2.0 * half);
    for (panel, pts) in [before, after].iter().enumerate() {
        let x0 = panel as u32 * (PANEL + 10);
        for (s, p) in pts.iter() {
            // x forward / east to the right, y left / north up.
            let u = ((p.x - cx) * scale + PANEL as f64 / 2.0).floor();
            let v = (PANEL as f64 / 2.0 - (p.y - cy) * scale).floor();
            if u < 0.0 || v < 0.0 || u >= PANEL as f64 || v >= PANEL as f64 {
                continue;
            }
            let c = COLOURS[s % COLOURS.len()];
            img.put_pixel(x0 + u as u32, v as u32, image::Rgb(c));
        }
    }
    for y in 0..PANEL {
        for x in PANEL..PANEL + 10 {
            img.put_pixel(x, y, image::Rgb([60, 60, 60]));
        }
    }
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}
