//! The PNG report: raw and corrected readings in three projections with the fitted ellipsoid
//! silhouette and the unit circle, coverage of directions, per-set residuals and the corrected
//! magnitudes over time. Every panel has a title, a colour legend and its axis ranges, drawn
//! with the crate's own bitmap font ([`crate::font`]). The layout:
//!
//! | row | columns x-y, x-z, y-z (row 4: three panels) |
//! |---|---|
//! | 0 | raw magnetometer (uT), blue; fitted ellipsoid silhouette, red |
//! | 1 | corrected field (unit = field norm), green; unit circle, black |
//! | 2 | raw accelerometer (m/s^2), blue; fitted ellipsoid silhouette, red |
//! | 3 | corrected specific force (unit = g), green; unit circle, black |
//! | 4 | set directions in the body frame (longitude/latitude; gravity blue, field red) / per-set whitened residual norm (accel blue, mag red; dashed: 3) / corrected norms over samples (accel blue, mag red; band 0.98-1.02) |
use calib_imu::{Estimate, Report};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use plotters::prelude::*;
use plotters::series::DashedLineSeries;

use crate::font;

/// Everything the report draws.
pub(crate) struct ReportData<'a> {
    pub estimate: &'a Estimate,
    pub report: &'a Report,
    pub accel: Vec<Vector3<f64>>,
    pub mag: Vec<Vector3<f64>>,
    /// geodesic grid cells hit by the gravity / field directions of the sets, and the total
    pub gravity_cells: usize,
    pub field_cells: usize,
    pub total_cells: usize,
}

const PANEL_PX: u32 = 300;
const ROWS: u32 = 5;
const COLS: u32 = 3;
/// At most this many samples per scatter panel.
const MAX_POINTS: usize = 4000;
const PROJECTIONS: [(usize, usize); 3] = [(0, 1), (0, 2), (1, 2)];

fn pe<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing: {e}")
}

fn subsample(v: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let step = v.len().div_ceil(MAX_POINTS).max(1);
    v.iter().step_by(step).copied().collect()
}

/// Silhouette of `{K u + b : |u| = 1}` projected on axes (i, j): the ellipse `P b + L (cos, sin)`
/// with `L L^T = P K K^T P^T`.
fn silhouette(k: &Matrix3<f64>, b: &Vector3<f64>, (i, j): (usize, usize), scale: f64) -> Vec<(f64, f64)> {
    let kk = k * k.transpose();
    let s = Matrix2::new(kk[(i, i)], kk[(i, j)], kk[(j, i)], kk[(j, j)]);
    let Some(ch) = s.cholesky() else { return Vec::new() };
    let l = ch.l();
    (0..=180)
        .map(|n| {
            let t = n as f64 / 180.0 * std::f64::consts::TAU;
            let p = l * Vector2::new(t.cos(), t.sin());
            ((b[i] + p.x) * scale, (b[j] + p.y) * scale)
        })
        .collect()
}

fn circle() -> Vec<(f64, f64)> {
    (0..=180)
        .map(|n| {
            let t = n as f64 / 180.0 * std::f64::consts::TAU;
            (t.cos(), t.sin())
        })
        .collect()
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn scatter_panel(
    area: &Area<'_>,
    pts: &[(f64, f64)],
    curve: &[(f64, f64)],
    centre: (f64, f64),
    point_color: RGBColor,
    curve_color: RGBColor,
) -> anyhow::Result<f64> {
    let half = pts
        .iter()
        .chain(curve)
        .map(|(x, y)| (x - centre.0).abs().max((y - centre.1).abs()))
        .filter(|v| v.is_finite())
        .fold(1e-12, f64::max)
        * 1.08;
    let mut chart = chart_builder(area)
        .build_cartesian_2d(centre.0 - half..centre.0 + half, centre.1 - half..centre.1 + half)
        .map_err(pe)?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(centre.0 - half, centre.1 - half), (centre.0 + half, centre.1 + half)],
            BLACK.stroke_width(1),
        )))
        .map_err(pe)?;
    // axes through the centre
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(centre.0 - half, centre.1), (centre.0 + half, centre.1)],
            RGBColor(200, 200, 200),
        )))
        .map_err(pe)?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(centre.0, centre.1 - half), (centre.0, centre.1 + half)],
            RGBColor(200, 200, 200),
        )))
        .map_err(pe)?;
    chart
        .draw_series(pts.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).map(|&p| Pixel::new(p, point_color)))
        .map_err(pe)?;
    chart.draw_series(LineSeries::new(curve.iter().copied(), curve_color.stroke_width(2))).map_err(pe)?;
    Ok(half)
}

/// Panel margins leave room for the title + legend above and the ranges below.
fn chart_builder<'a, 'b>(area: &'a Area<'b>) -> ChartBuilder<'a, 'b, BitMapBackend<'b>> {
    let mut b = ChartBuilder::on(area);
    b.margin(6).margin_top(TOP_PX).margin_bottom(BOTTOM_PX);
    b
}

/// Space above each plot (title at scale 2, legend at scale 1) and below (ranges).
const TOP_PX: u32 = 30;
const BOTTOM_PX: u32 = 14;

/// Title, legend (text in its colour) and a bottom line of one panel at (row, col).
fn label(
    root: &Area<'_>,
    (row, col): (usize, usize),
    title: &str,
    legend: &[(&str, RGBColor)],
    bottom: &str,
) -> anyhow::Result<()> {
    let (x, y) = ((col as u32 * PANEL_PX) as i32 + 6, (row as u32 * PANEL_PX) as i32);
    font::draw_text(root, (x, y + 3), title, 2, BLACK)?;
    let mut lx = x;
    for (text, color) in legend {
        font::draw_text(root, (lx, y + 20), text, 1, *color)?;
        lx += font::text_width(text, 1) + 9;
    }
    font::draw_text(root, (x, y + PANEL_PX as i32 - 10), bottom, 1, RGBColor(60, 60, 60))?;
    Ok(())
}

fn range_text(name: (&str, &str), centre: (f64, f64), half: f64, unit: &str) -> String {
    format!(
        "{} {:.2}..{:.2}  {} {:.2}..{:.2} {unit}",
        name.0,
        centre.0 - half,
        centre.0 + half,
        name.1,
        centre.1 - half,
        centre.1 + half
    )
}

fn project(v: &[Vector3<f64>], (i, j): (usize, usize), scale: f64) -> Vec<(f64, f64)> {
    v.iter().map(|p| (p[i] * scale, p[j] * scale)).collect()
}

/// Render the report as PNG bytes.
pub(crate) fn render_png(d: &ReportData<'_>) -> anyhow::Result<Vec<u8>> {
    let (w, h) = (PANEL_PX * COLS, PANEL_PX * ROWS);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    let e = d.estimate;
    let mag = subsample(&d.mag);
    let acc = subsample(&d.accel);
    let mag_c: Vec<Vector3<f64>> = mag.iter().filter_map(|v| e.correct_mag(v)).collect();
    let g = e.gravity_m_s2;
    let acc_c: Vec<Vector3<f64>> = acc.iter().filter_map(|v| e.correct_accel(v).map(|c| c / g)).collect();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        let panels = root.split_evenly((ROWS as usize, COLS as usize));
        let blue = RGBColor(30, 80, 200);
        let red = RGBColor(210, 30, 30);
        let green = RGBColor(20, 150, 60);
        let unit = circle();
        let names = ["X", "Y", "Z"];
        for (c, &ax) in PROJECTIONS.iter().enumerate() {
            let micro = 1e6;
            let an = (names[ax.0], names[ax.1]);
            let plane = format!("{}-{}", an.0, an.1);
            let sil = silhouette(&e.mag_gain, &e.mag_bias, ax, micro);
            let centre = (e.mag_bias[ax.0] * micro, e.mag_bias[ax.1] * micro);
            let half = scatter_panel(&panels[c], &project(&mag, ax, micro), &sil, centre, blue, red)?;
            label(
                &root,
                (0, c),
                &format!("RAW MAG {plane}"),
                &[("SAMPLES", blue), ("FITTED ELLIPSOID", red)],
                &range_text(an, centre, half, "UT"),
            )?;
            let half =
                scatter_panel(&panels[COLS as usize + c], &project(&mag_c, ax, 1.0), &unit, (0.0, 0.0), green, BLACK)?;
            label(
                &root,
                (1, c),
                &format!("CORRECTED MAG {plane}"),
                &[("CORRECTED", green), ("UNIT CIRCLE", BLACK)],
                &range_text(an, (0.0, 0.0), half, "X FIELD NORM"),
            )?;
            let sil = silhouette(&e.accel_gain, &e.accel_bias, ax, 1.0);
            let centre = (e.accel_bias[ax.0], e.accel_bias[ax.1]);
            let half = scatter_panel(&panels[2 * COLS as usize + c], &project(&acc, ax, 1.0), &sil, centre, blue, red)?;
            label(
                &root,
                (2, c),
                &format!("RAW ACCEL {plane}"),
                &[("SAMPLES", blue), ("FITTED ELLIPSOID", red)],
                &range_text(an, centre, half, "M/S2"),
            )?;
            let half = scatter_panel(
                &panels[3 * COLS as usize + c],
                &project(&acc_c, ax, 1.0),
                &unit,
                (0.0, 0.0),
                green,
                BLACK,
            )?;
            label(
                &root,
                (3, c),
                &format!("CORRECTED ACC {plane}"),
                &[("CORRECTED", green), ("UNIT CIRCLE", BLACK)],
                &range_text(an, (0.0, 0.0), half, "G"),
            )?;
        }
        let row4 = 4 * COLS as usize;
        // coverage: set directions in the body frame as longitude / latitude (deg)
        {
            let m = Vector3::new(e.dip_rad.cos(), 0.0, e.dip_rad.sin());
            let ll = |v: Vector3<f64>| (v.y.atan2(v.x).to_degrees(), v.z.clamp(-1.0, 1.0).asin().to_degrees());
            let gd: Vec<(f64, f64)> = e.body_from_earth.iter().map(|q| ll(q * Vector3::z())).collect();
            let fd: Vec<(f64, f64)> = e.body_from_earth.iter().map(|q| ll(q * m)).collect();
            let mut chart = chart_builder(&panels[row4]).build_cartesian_2d(-180.0..180.0, -90.0..90.0).map_err(pe)?;
            chart
                .draw_series(std::iter::once(Rectangle::new([(-180.0, -90.0), (180.0, 90.0)], BLACK.stroke_width(1))))
                .map_err(pe)?;
            for lat in [-60.0, -30.0, 0.0, 30.0, 60.0] {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(-180.0, lat), (180.0, lat)],
                        RGBColor(210, 210, 210),
                    )))
                    .map_err(pe)?;
            }
            chart.draw_series(gd.iter().map(|&p| Circle::new(p, 4, blue.filled()))).map_err(pe)?;
            chart.draw_series(fd.iter().map(|&p| Circle::new(p, 3, red.filled()))).map_err(pe)?;
            label(
                &root,
                (4, 0),
                "COVERAGE (BODY)",
                &[("GRAVITY", blue), ("FIELD", red), ("PER SET", BLACK)],
                &format!(
                    "LON/LAT DEG  CELLS G {}/{} F {}/{}",
                    d.gravity_cells, d.total_cells, d.field_cells, d.total_cells
                ),
            )?;
        }
        // per-set whitened residual norms
        {
            let res = &d.report.set_residuals;
            let n = res.len().max(1) as f64;
            let top = res.iter().map(|r| r.accel_whitened.norm().max(r.mag_whitened.norm())).fold(3.5, f64::max) * 1.1;
            let mut chart = chart_builder(&panels[row4 + 1]).build_cartesian_2d(0.0..n, 0.0..top).map_err(pe)?;
            chart
                .draw_series(std::iter::once(Rectangle::new([(0.0, 0.0), (n, top)], BLACK.stroke_width(1))))
                .map_err(pe)?;
            chart
                .draw_series(res.iter().enumerate().map(|(i, r)| {
                    Rectangle::new([(i as f64 + 0.1, 0.0), (i as f64 + 0.45, r.accel_whitened.norm())], blue.filled())
                }))
                .map_err(pe)?;
            chart
                .draw_series(res.iter().enumerate().map(|(i, r)| {
                    Rectangle::new([(i as f64 + 0.5, 0.0), (i as f64 + 0.85, r.mag_whitened.norm())], red.filled())
                }))
                .map_err(pe)?;
            chart
                .draw_series(DashedLineSeries::new(vec![(0.0, 3.0), (n, 3.0)], 6, 4, BLACK.stroke_width(1)))
                .map_err(pe)?;
            label(
                &root,
                (4, 1),
                "PER-SET RESIDUAL",
                &[("ACCEL", blue), ("MAG", red), ("- - 3", BLACK)],
                &format!("SETS 1..{}, WHITENED NORM 0..{top:.1}", res.len()),
            )?;
        }
        // corrected magnitudes over the samples
        {
            let na = acc_c.len().max(1) as f64;
            let nm = mag_c.len().max(1) as f64;
            let mut chart = chart_builder(&panels[row4 + 2]).build_cartesian_2d(0.0..1.0, 0.8..1.2).map_err(pe)?;
            chart
                .draw_series(std::iter::once(Rectangle::new([(0.0, 0.8), (1.0, 1.2)], BLACK.stroke_width(1))))
                .map_err(pe)?;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(0.0, 0.98), (1.0, 1.02)],
                    RGBColor(225, 225, 225).filled(),
                )))
                .map_err(pe)?;
            chart
                .draw_series(
                    acc_c.iter().enumerate().map(|(i, v)| Pixel::new((i as f64 / na, v.norm().clamp(0.8, 1.2)), blue)),
                )
                .map_err(pe)?;
            chart
                .draw_series(
                    mag_c.iter().enumerate().map(|(i, v)| Pixel::new((i as f64 / nm, v.norm().clamp(0.8, 1.2)), red)),
                )
                .map_err(pe)?;
            label(
                &root,
                (4, 2),
                "CORRECTED NORMS",
                &[("ACCEL", blue), ("MAG", red), ("BAND 0.98-1.02", RGBColor(150, 150, 150))],
                "SAMPLES IN ORDER, NORM 0.8..1.2",
            )?;
        }
        root.present().map_err(pe)?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow::anyhow!("image buffer size"))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
    Ok(png)
}
