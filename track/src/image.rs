//! Decoded colour frames: 8-bit RGB from PNG or JPEG files (depth images are
//! `mimic_learn::camera::DepthImage`).

use std::path::Path;

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width × height × 3` bytes.
    pub data: Vec<u8>,
}

/// Reads a colour frame (PNG or JPEG, by content), converting grey/RGBA/16-bit to 8-bit RGB.
pub fn read_rgb(path: &Path) -> Result<RgbImage, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot be read: {e}"))?;
    decode_rgb(&bytes)
}

/// Decodes a colour frame from PNG or JPEG bytes.
pub fn decode_rgb(bytes: &[u8]) -> Result<RgbImage, String> {
    if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
        decode_png_rgb(bytes)
    } else if bytes.starts_with(&[0xFF, 0xD8]) {
        decode_jpeg_rgb(bytes)
    } else {
        Err("neither a PNG nor a JPEG image".into())
    }
}

fn decode_jpeg_rgb(bytes: &[u8]) -> Result<RgbImage, String> {
    let mut decoder = jpeg_decoder::Decoder::new(bytes);
    let pixels = decoder.decode().map_err(|e| format!("corrupt JPEG: {e}"))?;
    let info = decoder.info().ok_or("corrupt JPEG: no frame header")?;
    let (width, height) = (info.width as usize, info.height as usize);
    let data = match info.pixel_format {
        jpeg_decoder::PixelFormat::RGB24 => pixels,
        jpeg_decoder::PixelFormat::L8 => pixels.iter().flat_map(|&g| [g, g, g]).collect(),
        other => return Err(format!("unsupported JPEG pixel format {other:?}")),
    };
    if data.len() != width * height * 3 {
        return Err("corrupt JPEG: truncated pixel data".into());
    }
    Ok(RgbImage {
        width,
        height,
        data,
    })
}

fn decode_png_rgb(bytes: &[u8]) -> Result<RgbImage, String> {
    let mut decoder = png::Decoder::new(bytes);
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("corrupt PNG: {e}"))?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("corrupt PNG: {e}"))?;
    let (width, height) = (info.width as usize, info.height as usize);
    let px = &buf[..info.buffer_size()];
    let data = match info.color_type {
        png::ColorType::Rgb => px.to_vec(),
        png::ColorType::Rgba => px
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => px.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => px
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        png::ColorType::Indexed => return Err("unexpanded palette PNG".into()),
    };
    Ok(RgbImage {
        width,
        height,
        data,
    })
}
