//! Minimal raster helpers for the image side: the input image struct, grey / HSV conversion,
//! Gaussian blur, Sobel gradients, Canny edges, binary morphology and connected components.
//!
//! Pixel convention (as calib-core's cameras and OpenCV): pixel `(i, j)` has its centre at
//! `(u, v) = (i, j)`.
use crate::error::SphereError;

/// Pixel layout of an [`Image`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    /// 3 bytes per pixel, R G B.
    Rgb8,
    /// 1 byte per pixel, grey.
    Mono8,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn channels(self) -> usize {
        match self {
            PixelFormat::Rgb8 => 3,
            PixelFormat::Mono8 => 1,
        }
    }
}

/// An 8-bit image, rows top to bottom, no padding between rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Layout of `data`.
    pub format: PixelFormat,
    /// `width * height * channels` bytes.
    pub data: Vec<u8>,
}

impl Image {
    /// Validated constructor: the byte count must match the size and format.
    pub fn new(width: usize, height: usize, format: PixelFormat, data: Vec<u8>) -> Result<Self, SphereError> {
        let expected = width * height * format.channels();
        if width == 0 || height == 0 || data.len() != expected {
            return Err(SphereError::ImageSize { width, height, expected, got: data.len() });
        }
        Ok(Self { width, height, format, data })
    }

    /// Each channel as a grey image (one for mono, three for RGB).
    pub fn channels(&self) -> Vec<GreyImage> {
        let c = self.format.channels();
        (0..c)
            .map(|k| GreyImage {
                width: self.width,
                height: self.height,
                data: self.data.iter().skip(k).step_by(c).map(|&v| v as f32).collect(),
            })
            .collect()
    }

    /// [`Image::grey`] downsampled by `s` ([`GreyImage::downsample`]) in one pass, without the
    /// full-resolution grey image.
    pub fn grey_downsampled(&self, s: usize) -> GreyImage {
        if s <= 1 {
            return self.grey();
        }
        let (w, h) = (self.width / s, self.height / s);
        let c = self.format.channels();
        let mut data = vec![0f32; w * h];
        let inv = 1.0 / (s * s) as f32;
        for y in 0..h {
            let dst = &mut data[y * w..(y + 1) * w];
            for sy in y * s..(y + 1) * s {
                let row = &self.data[sy * self.width * c..(sy * self.width + w * s) * c];
                for (d, block) in dst.iter_mut().zip(row.chunks_exact(s * c)) {
                    *d += match self.format {
                        PixelFormat::Mono8 => block.iter().map(|&v| v as f32).sum::<f32>(),
                        PixelFormat::Rgb8 => block
                            .chunks_exact(3)
                            .map(|p| 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32)
                            .sum::<f32>(),
                    };
                }
            }
            dst.iter_mut().for_each(|d| *d *= inv);
        }
        GreyImage { width: w, height: h, data }
    }

    /// Grey levels (0..255) as f32, Rec. 601 luma for RGB.
    pub fn grey(&self) -> GreyImage {
        let n = self.width * self.height;
        let mut out = Vec::with_capacity(n);
        match self.format {
            PixelFormat::Mono8 => out.extend(self.data.iter().map(|&v| v as f32)),
            PixelFormat::Rgb8 => {
                for p in self.data.chunks_exact(3) {
                    out.push(0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32);
                }
            }
        }
        GreyImage { width: self.width, height: self.height, data: out }
    }
}

/// A single-channel f32 image.
#[derive(Clone, Debug, PartialEq)]
pub struct GreyImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Row-major values.
    pub data: Vec<f32>,
}

impl GreyImage {
    /// Value at integer pixel (clamped to the border).
    #[inline]
    pub fn at(&self, x: isize, y: isize) -> f32 {
        let xc = x.clamp(0, self.width as isize - 1) as usize;
        let yc = y.clamp(0, self.height as isize - 1) as usize;
        self.data[yc * self.width + xc]
    }

    /// Bilinear sample at a sub-pixel position; `None` outside the image.
    pub fn bilinear(&self, u: f64, v: f64) -> Option<f64> {
        bilinear_sample(self.width, self.height, u, v, |x, y| self.at(x, y))
    }

    /// Separable Gaussian blur with standard deviation `sigma_px` (kernel radius 3 sigma).
    pub fn gaussian_blur(&self, sigma_px: f64) -> GreyImage {
        if sigma_px <= 0.0 {
            return self.clone();
        }
        let kernel = gaussian_kernel(sigma_px);
        let (w, h) = (self.width, self.height);
        let r = kernel.len() / 2;
        // Separable passes over edge-replicated (clamped) rows. Both passes accumulate the
        // kernel taps in the same order as a per-pixel dot product (bit-identical results) but
        // sweep whole rows per tap, which is cache friendly and vectorises.
        let mut tmp = vec![0f32; w * h];
        let mut line = vec![0f32; w + 2 * r];
        for y in 0..h {
            let row = &self.data[y * w..(y + 1) * w];
            for (i, l) in line.iter_mut().enumerate() {
                *l = row[i.saturating_sub(r).min(w - 1)];
            }
            let dst = &mut tmp[y * w..(y + 1) * w];
            for (k, &kv) in kernel.iter().enumerate() {
                for (d, &v) in dst.iter_mut().zip(&line[k..k + w]) {
                    *d += kv * v;
                }
            }
        }
        let mut out = vec![0f32; w * h];
        for y in 0..h {
            let dst = &mut out[y * w..(y + 1) * w];
            for (k, &kv) in kernel.iter().enumerate() {
                let sy = (y + k).saturating_sub(r).min(h - 1);
                for (d, &v) in dst.iter_mut().zip(&tmp[sy * w..(sy + 1) * w]) {
                    *d += kv * v;
                }
            }
        }
        GreyImage { width: w, height: h, data: out }
    }

    /// Sobel gradients (per pixel of intensity, i.e. the 3x3 Sobel sum divided by 8).
    pub fn sobel(&self) -> (Vec<f32>, Vec<f32>) {
        let (w, h) = (self.width, self.height);
        let mut gx = vec![0f32; w * h];
        let mut gy = vec![0f32; w * h];
        if w == 0 || h == 0 {
            return (gx, gy);
        }
        let d = &self.data;
        for y in 0..h {
            // Rows above / below, clamped at the border.
            let (ym, yp) = (y.saturating_sub(1), (y + 1).min(h - 1));
            let (rm, r0, rp) = (&d[ym * w..(ym + 1) * w], &d[y * w..(y + 1) * w], &d[yp * w..(yp + 1) * w]);
            for x in 0..w {
                let (xm, xp) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let sx = (rm[xp] + 2.0 * r0[xp] + rp[xp]) - (rm[xm] + 2.0 * r0[xm] + rp[xm]);
                let sy = (rp[xm] + 2.0 * rp[x] + rp[xp]) - (rm[xm] + 2.0 * rm[x] + rm[xp]);
                let i = y * w + x;
                gx[i] = sx / 8.0;
                gy[i] = sy / 8.0;
            }
        }
        (gx, gy)
    }

    /// Box-filter downsampling by an integer factor `s` (mean of each `s x s` block; the
    /// incomplete last row / column of blocks is dropped). Pixel `(i, j)` of the result has its
    /// centre at `((i + 0.5) s - 0.5, (j + 0.5) s - 0.5)` in this image.
    pub fn downsample(&self, s: usize) -> GreyImage {
        if s <= 1 {
            return self.clone();
        }
        let (w, h) = (self.width / s, self.height / s);
        let mut data = vec![0f32; w * h];
        let inv = 1.0 / (s * s) as f32;
        for y in 0..h {
            let dst = &mut data[y * w..(y + 1) * w];
            for sy in y * s..(y + 1) * s {
                let row = &self.data[sy * self.width..sy * self.width + w * s];
                for (d, block) in dst.iter_mut().zip(row.chunks_exact(s)) {
                    *d += block.iter().sum::<f32>();
                }
            }
            dst.iter_mut().for_each(|d| *d *= inv);
        }
        GreyImage { width: w, height: h, data }
    }
}

/// A Gaussian-blurred view of one channel of an [`Image`] evaluated on demand, pixel by
/// pixel, with caches of the row pass and of the result: the values are bit-identical to
/// those of [`GreyImage::gaussian_blur`] of [`Image::channels`] (same taps, same summation
/// order, same clamped borders), but only the pixels that are read are computed (the contour
/// profiles read a thin annulus, a few percent of the image).
#[derive(Clone, Debug)]
pub struct LazyBlur<'a> {
    data: &'a [u8],
    stride: usize,
    offset: usize,
    width: usize,
    height: usize,
    kernel: Vec<f32>,
    /// Row-pass values.
    rows: TileCache,
    /// Blurred values.
    done: TileCache,
}

/// Dense f32 cache allocated in 16 x 16 tiles on first use; NaN = not computed (the blurred
/// values of 8-bit data are never NaN).
#[derive(Clone, Debug)]
struct TileCache {
    tiles_x: usize,
    tiles: Vec<Option<Box<[f32]>>>,
}

const TILE: usize = 16;

impl TileCache {
    fn new(width: usize, height: usize) -> Self {
        let tiles_x = width.div_ceil(TILE);
        Self { tiles_x, tiles: vec![None; tiles_x * height.div_ceil(TILE)] }
    }

    fn slot(&mut self, x: usize, y: usize) -> &mut f32 {
        let t = (y / TILE) * self.tiles_x + x / TILE;
        let tile = self.tiles[t].get_or_insert_with(|| vec![f32::NAN; TILE * TILE].into_boxed_slice());
        &mut tile[(y % TILE) * TILE + x % TILE]
    }
}

impl<'a> LazyBlur<'a> {
    /// Blur of channel `channel` of `img` with standard deviation `sigma_px` (kernel radius
    /// 3 sigma; `<= 0`: none). A channel index beyond the image's channels reads the last one.
    pub fn channel(img: &'a Image, channel: usize, sigma_px: f64) -> Self {
        let stride = img.format.channels();
        Self {
            data: &img.data,
            stride,
            offset: channel.min(stride - 1),
            width: img.width,
            height: img.height,
            kernel: gaussian_kernel(sigma_px),
            rows: TileCache::new(img.width, img.height),
            done: TileCache::new(img.width, img.height),
        }
    }

    /// One lazily blurred view per channel of `img`.
    pub fn channels(img: &'a Image, sigma_px: f64) -> Vec<Self> {
        (0..img.format.channels()).map(|k| Self::channel(img, k, sigma_px)).collect()
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row pass at pixel `(x, y)` (in range).
    fn row_pass(&mut self, x: usize, y: usize) -> f32 {
        let cached = *self.rows.slot(x, y);
        if !cached.is_nan() {
            return cached;
        }
        let r = self.kernel.len() / 2;
        let base = y * self.width;
        let mut hs = 0f32;
        for (j, &kj) in self.kernel.iter().enumerate() {
            let sx = (x + j).saturating_sub(r).min(self.width - 1);
            hs += kj * self.data[(base + sx) * self.stride + self.offset] as f32;
        }
        *self.rows.slot(x, y) = hs;
        hs
    }

    /// Blurred value at integer pixel (clamped to the border).
    pub fn at(&mut self, x: isize, y: isize) -> f32 {
        let (w, h) = (self.width, self.height);
        let xc = x.clamp(0, w as isize - 1) as usize;
        let yc = y.clamp(0, h as isize - 1) as usize;
        let cached = *self.done.slot(xc, yc);
        if !cached.is_nan() {
            return cached;
        }
        let r = self.kernel.len() / 2;
        let mut acc = 0f32;
        for k in 0..self.kernel.len() {
            let sy = (yc + k).saturating_sub(r).min(h - 1);
            acc += self.kernel[k] * self.row_pass(xc, sy);
        }
        *self.done.slot(xc, yc) = acc;
        acc
    }

    /// Bilinear sample of the blurred image at a sub-pixel position; `None` outside the image
    /// (same arithmetic as [`GreyImage::bilinear`]).
    pub fn bilinear(&mut self, u: f64, v: f64) -> Option<f64> {
        let (w, h) = (self.width, self.height);
        bilinear_sample(w, h, u, v, |x, y| self.at(x, y))
    }
}

/// Normalised Gaussian taps of standard deviation `sigma_px`, radius `ceil(3 sigma)`; `[1]`
/// for `sigma_px <= 0`.
fn gaussian_kernel(sigma_px: f64) -> Vec<f32> {
    if sigma_px <= 0.0 {
        return vec![1.0];
    }
    let radius = (3.0 * sigma_px).ceil() as isize;
    let mut kernel: Vec<f32> =
        (-radius..=radius).map(|i| (-(i * i) as f64 / (2.0 * sigma_px * sigma_px)).exp() as f32).collect();
    let s: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= s);
    kernel
}

/// One Canny edge pixel with its gradient.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgePixel {
    /// Column.
    pub x: usize,
    /// Row.
    pub y: usize,
    /// Gradient along u (grey levels per pixel).
    pub gx: f32,
    /// Gradient along v.
    pub gy: f32,
}

/// Canny edges: non-maximum suppression along the quantised gradient direction, then
/// hysteresis between `low` and `high` (gradient magnitude, grey levels per pixel).
pub fn canny(img: &GreyImage, low: f32, high: f32) -> Vec<EdgePixel> {
    let (gx, gy) = img.sobel();
    canny_from_gradients(img.width, img.height, &gx, &gy, low, high)
}

/// [`canny`] on precomputed Sobel gradients (`gx`, `gy` of a `w x h` image, row-major).
pub fn canny_from_gradients(w: usize, h: usize, gx: &[f32], gy: &[f32], low: f32, high: f32) -> Vec<EdgePixel> {
    let mag: Vec<f32> = gx.iter().zip(gy).map(|(a, b)| (a * a + b * b).sqrt()).collect();
    // 0 = suppressed, 1 = weak, 2 = strong
    let mut state = vec![0u8; w * h];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let m = mag[i];
            if m < low {
                continue;
            }
            let (ax, ay) = (gx[i], gy[i]);
            // Quantise the direction into 0, 45, 90, 135 degrees.
            let t = ay.atan2(ax).to_degrees();
            let t = if t < 0.0 { t + 180.0 } else { t };
            let (dx, dy): (isize, isize) = if !(22.5..157.5).contains(&t) {
                (1, 0)
            } else if t < 67.5 {
                (1, 1)
            } else if t < 112.5 {
                (0, 1)
            } else {
                (-1, 1)
            };
            let n1 = mag[(y as isize + dy) as usize * w + (x as isize + dx) as usize];
            let n2 = mag[(y as isize - dy) as usize * w + (x as isize - dx) as usize];
            if m >= n1 && m > n2 {
                state[i] = if m >= high { 2 } else { 1 };
            }
        }
    }
    let mut stack: Vec<usize> = (0..w * h).filter(|&i| state[i] == 2).collect();
    let mut keep = vec![false; w * h];
    for &i in &stack {
        keep[i] = true;
    }
    while let Some(i) = stack.pop() {
        let (x, y) = ((i % w) as isize, (i / w) as isize);
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if !keep[j] && state[j] >= 1 {
                    keep[j] = true;
                    stack.push(j);
                }
            }
        }
    }
    (0..w * h).filter(|&i| keep[i]).map(|i| EdgePixel { x: i % w, y: i / w, gx: gx[i], gy: gy[i] }).collect()
}

/// A binary mask.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Row-major, true = on.
    pub data: Vec<bool>,
}

impl Mask {
    /// Value at a pixel; false outside.
    #[inline]
    pub fn get(&self, x: isize, y: isize) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.width
            && (y as usize) < self.height
            && self.data[y as usize * self.width + x as usize]
    }

    /// 3x3 erosion / dilation (pixels outside the mask count as off), as two exact separable
    /// 1x3 passes: a row pass then a column pass.
    fn morph(&self, dilate: bool) -> Mask {
        let (w, h) = (self.width, self.height);
        let op = |a: bool, b: bool| if dilate { a | b } else { a & b };
        let mut tmp = vec![false; w * h];
        for y in 0..h {
            let row = &self.data[y * w..(y + 1) * w];
            let dst = &mut tmp[y * w..(y + 1) * w];
            for x in 0..w {
                let l = if x > 0 { row[x - 1] } else { false };
                let r = if x + 1 < w { row[x + 1] } else { false };
                dst[x] = op(op(l, row[x]), r);
            }
        }
        let mut out = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                let u = if y > 0 { tmp[(y - 1) * w + x] } else { false };
                let d = if y + 1 < h { tmp[(y + 1) * w + x] } else { false };
                out[y * w + x] = op(op(u, tmp[y * w + x]), d);
            }
        }
        Mask { width: w, height: h, data: out }
    }

    /// 3x3 opening followed by 3x3 closing.
    pub fn open_close(&self) -> Mask {
        self.morph(false).morph(true).morph(true).morph(false)
    }

    /// Fill holes: off pixels not 4-connected to the border become on.
    pub fn fill_holes(&self) -> Mask {
        let (w, h) = (self.width, self.height);
        let mut outside = vec![false; w * h];
        let mut stack = Vec::new();
        for x in 0..w {
            for y in [0, h - 1] {
                stack.push(y * w + x);
            }
        }
        for y in 0..h {
            for x in [0, w - 1] {
                stack.push(y * w + x);
            }
        }
        while let Some(i) = stack.pop() {
            if outside[i] || self.data[i] {
                continue;
            }
            outside[i] = true;
            let (x, y) = (i % w, i / w);
            if x > 0 {
                stack.push(i - 1);
            }
            if x + 1 < w {
                stack.push(i + 1);
            }
            if y > 0 {
                stack.push(i - w);
            }
            if y + 1 < h {
                stack.push(i + w);
            }
        }
        Mask { width: w, height: h, data: outside.iter().map(|o| !o).collect() }
    }
}

/// Statistics of one 4-connected component.
#[derive(Clone, Debug, PartialEq)]
pub struct Component {
    /// Pixel indices (row-major) of the component.
    pub pixels: Vec<usize>,
    /// Number of crack edges between the component and the rest (4-neighbour pairs).
    pub crack_edges: usize,
}

impl Component {
    /// Area, pixels.
    pub fn area(&self) -> usize {
        self.pixels.len()
    }

    /// Perimeter estimate: crack length times pi/4 (unbiased for discs).
    pub fn perimeter(&self) -> f64 {
        self.crack_edges as f64 * std::f64::consts::FRAC_PI_4
    }

    /// Circularity `4 pi A / P^2` (1 for a disc).
    pub fn circularity(&self) -> f64 {
        let p = self.perimeter();
        if p <= 0.0 {
            return 0.0;
        }
        4.0 * std::f64::consts::PI * self.area() as f64 / (p * p)
    }
}

/// 4-connected components of a mask with at least `min_area` pixels.
pub fn connected_components(mask: &Mask, min_area: usize) -> Vec<Component> {
    let (w, h) = (mask.width, mask.height);
    let mut label = vec![false; w * h];
    let mut out = Vec::new();
    for start in 0..w * h {
        if !mask.data[start] || label[start] {
            continue;
        }
        let mut pixels = Vec::new();
        let mut crack = 0usize;
        let mut stack = vec![start];
        label[start] = true;
        while let Some(i) = stack.pop() {
            pixels.push(i);
            let (x, y) = ((i % w) as isize, (i / w) as isize);
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let (nx, ny) = (x + dx, y + dy);
                if !mask.get(nx, ny) {
                    crack += 1;
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if !label[j] {
                    label[j] = true;
                    stack.push(j);
                }
            }
        }
        if pixels.len() >= min_area {
            out.push(Component { pixels, crack_edges: crack });
        }
    }
    out
}

/// Hue (degrees, 0..360), saturation and value (0..1) of an RGB pixel.
pub fn rgb_to_hsv(r: u8, g: u8, b: u8) -> (f64, f64, f64) {
    let (r, g, b) = (r as f64 / 255.0, g as f64 / 255.0, b as f64 / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let s = if max > 0.0 { d / max } else { 0.0 };
    let h = if d <= 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    (h, s, max)
}

/// Colour mask: hue within `hue_window_deg` of `hue_deg` (circular), saturation above `s_min`
/// and value above `v_min`. A mono image gives an empty mask.
pub fn colour_mask(img: &Image, hue_deg: f64, hue_window_deg: f64, s_min: f64, v_min: f64) -> Mask {
    let n = img.width * img.height;
    let data = match img.format {
        PixelFormat::Mono8 => vec![false; n],
        PixelFormat::Rgb8 => img
            .data
            .chunks_exact(3)
            .map(|p| {
                // Cheap rejection on saturation and value first (exactly those of rgb_to_hsv);
                // the hue is only computed for the few pixels that pass.
                let (r, g, b) = (p[0] as f64 / 255.0, p[1] as f64 / 255.0, p[2] as f64 / 255.0);
                let max = r.max(g).max(b);
                let min = r.min(g).min(b);
                let s = if max > 0.0 { (max - min) / max } else { 0.0 };
                if !(s > s_min && max > v_min) {
                    return false;
                }
                let (h, s, v) = rgb_to_hsv(p[0], p[1], p[2]);
                let dh = (h - hue_deg + 180.0).rem_euclid(360.0) - 180.0;
                dh.abs() <= hue_window_deg && s > s_min && v > v_min
            })
            .collect(),
    };
    Mask { width: img.width, height: img.height, data }
}

/// Saturation channel scaled to 0..255 (the scalar image used to locate colour-target edges).
pub fn saturation_image(img: &Image) -> GreyImage {
    let data = match img.format {
        PixelFormat::Mono8 => img.data.iter().map(|&v| v as f32).collect(),
        PixelFormat::Rgb8 => {
            img.data.chunks_exact(3).map(|p| (rgb_to_hsv(p[0], p[1], p[2]).1 * 255.0) as f32).collect()
        }
    };
    GreyImage { width: img.width, height: img.height, data }
}

/// 2-D convex hull (monotone chain) of integer points; returns its area (pixels^2).
pub fn convex_hull_area(points: &[(i64, i64)]) -> f64 {
    let mut p: Vec<(i64, i64)> = points.to_vec();
    p.sort_unstable();
    p.dedup();
    if p.len() < 3 {
        return 0.0;
    }
    let cross = |o: (i64, i64), a: (i64, i64), b: (i64, i64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut hull: Vec<(i64, i64)> = Vec::with_capacity(2 * p.len());
    for &q in &p {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0 {
            hull.pop();
        }
        hull.push(q);
    }
    let lower = hull.len() + 1;
    for &q in p.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0 {
            hull.pop();
        }
        hull.push(q);
    }
    hull.pop();
    let mut a = 0i64;
    for i in 0..hull.len() {
        let (x0, y0) = hull[i];
        let (x1, y1) = hull[(i + 1) % hull.len()];
        a += x0 * y1 - x1 * y0;
    }
    a.abs() as f64 / 2.0
}

/// Bilinear interpolation of `at` (clamped pixel access) at a sub-pixel position of a
/// `width x height` image; `None` outside it.
fn bilinear_sample(
    width: usize,
    height: usize,
    u: f64,
    v: f64,
    mut at: impl FnMut(isize, isize) -> f32,
) -> Option<f64> {
    if !(u >= 0.0 && v >= 0.0 && u <= (width - 1) as f64 && v <= (height - 1) as f64) {
        return None;
    }
    let x0 = u.floor() as isize;
    let y0 = v.floor() as isize;
    let fx = u - x0 as f64;
    let fy = v - y0 as f64;
    let a = at(x0, y0) as f64;
    let b = at(x0 + 1, y0) as f64;
    let c = at(x0, y0 + 1) as f64;
    let d = at(x0 + 1, y0 + 1) as f64;
    Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc_mask(w: usize, h: usize, cx: f64, cy: f64, r: f64) -> Mask {
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                (x - cx).powi(2) + (y - cy).powi(2) <= r * r
            })
            .collect();
        Mask { width: w, height: h, data }
    }

    #[test]
    fn disc_component_is_circular() {
        let m = disc_mask(100, 100, 50.3, 49.7, 30.0);
        let cs = connected_components(&m, 10);
        assert_eq!(cs.len(), 1);
        // Digital disc of radius 30: area within 1 % of pi r^2, circularity within 5 % of 1.
        let a = cs[0].area() as f64;
        assert!((a / (std::f64::consts::PI * 900.0) - 1.0).abs() < 0.01, "{a}");
        assert!((cs[0].circularity() - 1.0).abs() < 0.05, "{}", cs[0].circularity());
    }

    #[test]
    fn hull_of_square() {
        let pts = [(0, 0), (10, 0), (10, 10), (0, 10), (5, 5)];
        assert_eq!(convex_hull_area(&pts), 100.0);
    }

    #[test]
    fn hsv_of_orange() {
        let (h, s, v) = rgb_to_hsv(230, 120, 30);
        assert!((h - 27.0).abs() < 1.0 && s > 0.8 && v > 0.85, "{h} {s} {v}");
    }

    #[test]
    fn fill_holes_fills_ring() {
        let mut m = disc_mask(40, 40, 20.0, 20.0, 10.0);
        let hole = disc_mask(40, 40, 20.0, 20.0, 4.0);
        for (a, b) in m.data.iter_mut().zip(&hole.data) {
            *a &= !b;
        }
        let f = m.fill_holes();
        assert!(f.get(20, 20) && !f.get(2, 2));
    }

    #[test]
    fn lazy_blur_matches_full_blur_and_downsample_averages() {
        let (w, h) = (37, 23);
        let data: Vec<u8> = (0..w * h * 3).map(|i| ((i * 7919) % 251) as u8).collect();
        let img = Image::new(w, h, PixelFormat::Rgb8, data).unwrap();
        let chans = img.channels();
        for sigma in [0.0, 0.7, 1.2] {
            for (k, ch) in chans.iter().enumerate() {
                let full = ch.gaussian_blur(sigma);
                let mut lazy = LazyBlur::channel(&img, k, sigma);
                // Bit-identical, borders included.
                for y in 0..h {
                    for x in 0..w {
                        assert_eq!(lazy.at(x as isize, y as isize), full.data[y * w + x], "{sigma} {x} {y}");
                    }
                }
                assert_eq!(lazy.bilinear(3.3, 20.9), full.bilinear(3.3, 20.9));
            }
        }
        let g = img.grey();
        let d = g.downsample(4);
        assert_eq!((d.width, d.height), (9, 5));
        let mean: f32 =
            (0..4).flat_map(|y| (4..8).map(move |x| (x, y))).map(|(x, y)| g.data[y * w + x]).sum::<f32>() / 16.0;
        // Mean of the 4x4 block (1, 0); the one-pass version agrees to float rounding.
        assert!((d.data[1] - mean).abs() < 1e-3, "{} {mean}", d.data[1]);
        let d2 = img.grey_downsampled(4);
        assert!(d.data.iter().zip(&d2.data).all(|(a, b)| (a - b).abs() < 1e-3));
    }

    #[test]
    fn canny_finds_step_edge() {
        let (w, h) = (40, 20);
        let data = (0..w * h).map(|i| if i % w < 20 { 50.0 } else { 200.0 }).collect();
        let g = GreyImage { width: w, height: h, data }.gaussian_blur(1.0);
        let e = canny(&g, 5.0, 20.0);
        assert!(!e.is_empty());
        assert!(e.iter().all(|p| p.x == 19 || p.x == 20));
    }
}
