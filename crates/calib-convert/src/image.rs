//! `sensor_msgs/Image` and `CompressedImage` to 8-bit gray or RGB pixel buffers.
use calib_msgs::sensor_msgs::{CompressedImage, Image};

use crate::Error;

/// Pixel layout of a [`Pixels`] buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// One byte per pixel.
    Gray8,
    /// Three bytes per pixel, R G B.
    Rgb8,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn channels(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Rgb8 => 3,
        }
    }
}

/// A tightly packed row-major image (no row padding).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pixels {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Layout.
    pub format: PixelFormat,
    /// `width * height * channels` bytes.
    pub data: Vec<u8>,
}

impl Pixels {
    /// Pixel at (column, row) as a slice of `channels` bytes; `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<&[u8]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let c = self.format.channels();
        let i = (y as usize * self.width as usize + x as usize) * c;
        self.data.get(i..i + c)
    }
}

#[derive(Debug, Clone, Copy)]
enum Src {
    Mono8,
    Mono16,
    Rgb8,
    Bgr8,
    Rgba8,
    Bgra8,
}

impl Src {
    fn parse(encoding: &str) -> Result<Src, Error> {
        Ok(match encoding.to_ascii_lowercase().as_str() {
            "mono8" | "8uc1" => Src::Mono8,
            "mono16" | "16uc1" => Src::Mono16,
            "rgb8" => Src::Rgb8,
            "bgr8" | "8uc3" => Src::Bgr8,
            "rgba8" => Src::Rgba8,
            "bgra8" | "8uc4" => Src::Bgra8,
            _ => return Err(Error::UnsupportedEncoding(encoding.to_string())),
        })
    }
    fn bytes_per_pixel(self) -> usize {
        match self {
            Src::Mono8 => 1,
            Src::Mono16 => 2,
            Src::Rgb8 | Src::Bgr8 => 3,
            Src::Rgba8 | Src::Bgra8 => 4,
        }
    }
}

/// ITU-R BT.601 luma in integer arithmetic (weights sum to 256).
fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8
}

fn check<B: AsRef<[u8]>>(msg: &Image<B>) -> Result<Src, Error> {
    let src = Src::parse(&msg.encoding)?;
    let bpp = src.bytes_per_pixel();
    if (msg.step as usize) < msg.width as usize * bpp {
        return Err(Error::StepTooSmall {
            step: msg.step,
            width: msg.width,
            bytes_per_pixel: bpp,
            encoding: msg.encoding.clone(),
        });
    }
    let expected = msg.height as usize * msg.step as usize;
    let got = msg.data.as_ref().len();
    if got < expected {
        return Err(Error::DataTooShort {
            what: "Image",
            expected,
            got,
            detail: format!("height {} * step {}", msg.height, msg.step),
        });
    }
    Ok(src)
}

/// Check an image's encoding and sizes without converting it.
pub fn validate<B: AsRef<[u8]>>(msg: &Image<B>) -> Result<(), Error> {
    check(msg).map(|_| ())
}

/// Convert to `format`. mono16 keeps its high byte; colour to gray uses BT.601 luma; gray to
/// RGB replicates the channel.
pub fn image_to<B: AsRef<[u8]>>(msg: &Image<B>, format: PixelFormat) -> Result<Pixels, Error> {
    let src = check(msg)?;
    let (w, h) = (msg.width as usize, msg.height as usize);
    let data = msg.data.as_ref();
    let mut out = Vec::with_capacity(w * h * format.channels());
    let be = msg.is_bigendian != 0;
    for row in 0..h {
        let r = &data[row * msg.step as usize..];
        for col in 0..w {
            let (red, green, blue) = match src {
                Src::Mono8 => {
                    let v = r[col];
                    (v, v, v)
                }
                Src::Mono16 => {
                    let v = if be { r[2 * col] } else { r[2 * col + 1] };
                    (v, v, v)
                }
                Src::Rgb8 => (r[3 * col], r[3 * col + 1], r[3 * col + 2]),
                Src::Bgr8 => (r[3 * col + 2], r[3 * col + 1], r[3 * col]),
                Src::Rgba8 => (r[4 * col], r[4 * col + 1], r[4 * col + 2]),
                Src::Bgra8 => (r[4 * col + 2], r[4 * col + 1], r[4 * col]),
            };
            match format {
                PixelFormat::Gray8 => out.push(match src {
                    Src::Mono8 | Src::Mono16 => red,
                    _ => luma(red, green, blue),
                }),
                PixelFormat::Rgb8 => out.extend_from_slice(&[red, green, blue]),
            }
        }
    }
    Ok(Pixels { width: msg.width, height: msg.height, format, data: out })
}

/// Gray8 of an Image.
pub fn image_to_gray8<B: AsRef<[u8]>>(msg: &Image<B>) -> Result<Pixels, Error> {
    image_to(msg, PixelFormat::Gray8)
}

/// Rgb8 of an Image.
pub fn image_to_rgb8<B: AsRef<[u8]>>(msg: &Image<B>) -> Result<Pixels, Error> {
    image_to(msg, PixelFormat::Rgb8)
}

/// Decode a PNG or JPEG CompressedImage (format detected from the bytes) to `format`.
pub fn compressed_to<B: AsRef<[u8]>>(msg: &CompressedImage<B>, format: PixelFormat) -> Result<Pixels, Error> {
    let bytes = msg.data.as_ref();
    let img = ::image::load_from_memory(bytes).map_err(|source| Error::Decode {
        format: msg.format.clone(),
        bytes: bytes.len(),
        source,
    })?;
    let (width, height) = (img.width(), img.height());
    let data = match format {
        PixelFormat::Gray8 => img.into_luma8().into_raw(),
        PixelFormat::Rgb8 => img.into_rgb8().into_raw(),
    };
    Ok(Pixels { width, height, format, data })
}

/// Build a packed `mono8` / `rgb8` Image from pixels (for outputs such as overlays).
pub fn pixels_to_image(p: &Pixels) -> Image {
    let encoding = match p.format {
        PixelFormat::Gray8 => "mono8",
        PixelFormat::Rgb8 => "rgb8",
    };
    Image {
        header: Default::default(),
        height: p.height,
        width: p.width,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: p.width * p.format.channels() as u32,
        data: p.data.clone(),
    }
}

/// Encode pixels as PNG bytes (for result files).
pub fn encode_png(p: &Pixels) -> Result<Vec<u8>, Error> {
    let mut out = std::io::Cursor::new(Vec::new());
    let color = match p.format {
        PixelFormat::Gray8 => ::image::ExtendedColorType::L8,
        PixelFormat::Rgb8 => ::image::ExtendedColorType::Rgb8,
    };
    ::image::write_buffer_with_format(&mut out, &p.data, p.width, p.height, color, ::image::ImageFormat::Png)
        .map_err(|source| Error::Decode { format: "png (encode)".into(), bytes: p.data.len(), source })?;
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(encoding: &str, w: u32, h: u32, step: u32, data: Vec<u8>) -> Image {
        Image { encoding: encoding.into(), width: w, height: h, step, data, ..Default::default() }
    }

    #[test]
    fn colour_orders_and_padding() {
        // 2x1 with 2 bytes of row padding.
        let bgr = img("bgr8", 2, 1, 8, vec![10, 20, 30, 40, 50, 60, 0, 0]);
        let rgb = image_to_rgb8(&bgr).unwrap();
        assert_eq!(rgb.data, vec![30, 20, 10, 60, 50, 40]);
        let bgra = img("bgra8", 1, 1, 4, vec![10, 20, 30, 255]);
        assert_eq!(image_to_rgb8(&bgra).unwrap().data, vec![30, 20, 10]);
        let rgba = img("rgba8", 1, 1, 4, vec![10, 20, 30, 255]);
        assert_eq!(image_to_rgb8(&rgba).unwrap().data, vec![10, 20, 30]);
        let white = img("rgb8", 1, 1, 3, vec![255, 255, 255]);
        assert_eq!(image_to_gray8(&white).unwrap().data, vec![255]);
    }

    #[test]
    fn mono16_both_endians() {
        let le = img("mono16", 1, 1, 2, vec![0x34, 0x12]);
        assert_eq!(image_to_gray8(&le).unwrap().data, vec![0x12]);
        let mut be = img("mono16", 1, 1, 2, vec![0x12, 0x34]);
        be.is_bigendian = 1;
        assert_eq!(image_to_gray8(&be).unwrap().data, vec![0x12]);
    }

    #[test]
    fn errors() {
        let short = img("mono8", 4, 4, 4, vec![0; 15]);
        assert!(matches!(image_to_gray8(&short), Err(Error::DataTooShort { expected: 16, got: 15, .. })));
        let step = img("rgb8", 4, 1, 8, vec![0; 12]);
        assert!(matches!(image_to_gray8(&step), Err(Error::StepTooSmall { bytes_per_pixel: 3, .. })));
        let enc = img("yuv422", 1, 1, 2, vec![0; 2]);
        assert!(matches!(image_to_gray8(&enc), Err(Error::UnsupportedEncoding(_))));
        let bad = CompressedImage { format: "png".into(), data: vec![1, 2, 3], ..Default::default() };
        assert!(matches!(compressed_to(&bad, PixelFormat::Gray8), Err(Error::Decode { bytes: 3, .. })));
    }

    #[test]
    fn png_round_trip() {
        let p = Pixels { width: 3, height: 2, format: PixelFormat::Rgb8, data: (0..18).map(|i| i * 10).collect() };
        let png = encode_png(&p).unwrap();
        let msg = CompressedImage { format: "png".into(), data: png, ..Default::default() };
        assert_eq!(compressed_to(&msg, PixelFormat::Rgb8).unwrap(), p);
        let gray = compressed_to(&msg, PixelFormat::Gray8).unwrap();
        assert_eq!((gray.width, gray.height, gray.data.len()), (3, 2, 6));
        let back = image_to_rgb8(&pixels_to_image(&p)).unwrap();
        assert_eq!(back, p);
    }
}
