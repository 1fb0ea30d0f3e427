//! Loading images defensively: a batch must never stop, crash or read garbage because of
//! one bad file. Sizes are checked from the header before any pixel is decoded, formats are
//! recognised by content (some `.jpg` files are really BMPs), and a JPEG without its
//! end-of-image marker is refused, since the decoder would return grey rows for the
//! missing part as if nothing were wrong.

use std::io::Cursor;
use std::path::Path;

use image::{ImageFormat, ImageReader, Limits, RgbImage};

use crate::error::ReadError;

/// Limits on what will be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecodeLimits {
    /// Largest accepted file, bytes.
    pub max_file_bytes: u64,
    /// Largest accepted image, pixels (width times height), checked before decoding.
    pub max_pixels: u64,
    /// Largest accepted side, pixels.
    pub max_side_px: u32,
}

impl Default for DecodeLimits {
    fn default() -> Self {
        DecodeLimits {
            max_file_bytes: 64 << 20,
            // 24 Mpx: four times a 4K frame; far beyond any PTZ camera's still.
            max_pixels: 24_000_000,
            max_side_px: 16_384,
        }
    }
}

fn bad(reason: impl Into<String>) -> ReadError {
    ReadError::Decode {
        reason: reason.into(),
    }
}

/// Reads and decodes an image file into RGB.
pub fn load_rgb(path: &Path, limits: &DecodeLimits) -> Result<RgbImage, ReadError> {
    let meta = std::fs::metadata(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if meta.len() > limits.max_file_bytes {
        return Err(bad(format!(
            "file is {} bytes, more than the {} byte limit",
            meta.len(),
            limits.max_file_bytes
        )));
    }
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode_rgb(&bytes, limits)
}

/// Decodes image bytes into RGB, refusing empty, unknown, oversized and truncated data.
pub fn decode_rgb(bytes: &[u8], limits: &DecodeLimits) -> Result<RgbImage, ReadError> {
    if bytes.is_empty() {
        return Err(bad("empty file"));
    }
    let format =
        image::guess_format(bytes).map_err(|_| bad("not an image (unrecognised format)"))?;
    if !matches!(
        format,
        ImageFormat::Jpeg | ImageFormat::Png | ImageFormat::Bmp
    ) {
        return Err(bad(format!("unsupported image format {format:?}")));
    }
    let reader = ImageReader::with_format(Cursor::new(bytes), format);
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| bad(format!("cannot read the {format:?} header: {e}")))?;
    if w == 0 || h == 0 {
        return Err(bad(format!("image has no pixels ({w}x{h})")));
    }
    if w > limits.max_side_px || h > limits.max_side_px || w as u64 * h as u64 > limits.max_pixels {
        return Err(bad(format!(
            "image is {w}x{h} px, beyond the limit of {} px",
            limits.max_pixels
        )));
    }
    if format == ImageFormat::Jpeg && !jpeg_has_end_marker(bytes) {
        return Err(bad("truncated JPEG (no end-of-image marker)"));
    }
    let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
    let mut decode_limits = Limits::default();
    decode_limits.max_image_width = Some(limits.max_side_px);
    decode_limits.max_image_height = Some(limits.max_side_px);
    decode_limits.max_alloc = Some(limits.max_pixels * 8);
    reader.limits(decode_limits);
    let image = reader
        .decode()
        .map_err(|e| bad(format!("{format:?} decode error: {e}")))?;
    Ok(image.to_rgb8())
}

/// Whether the last marker of a JPEG stream is EOI (`FF D9`), allowing trailing padding.
fn jpeg_has_end_marker(bytes: &[u8]) -> bool {
    let trimmed = bytes
        .iter()
        .rposition(|&b| b != 0x00 && b != 0xff)
        .map(|i| &bytes[..=i])
        .unwrap_or(bytes);
    // The EOI marker's second byte is the last non-padding byte, preceded by FF.
    trimmed.len() >= 2 && trimmed[trimmed.len() - 1] == 0xd9 && trimmed[trimmed.len() - 2] == 0xff
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jpeg_bytes() -> Vec<u8> {
        let img = RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, 128])
        });
        let mut out = Vec::new();
        img.write_to(&mut Cursor::new(&mut out), ImageFormat::Jpeg)
            .unwrap();
        out
    }

    fn reason(r: Result<RgbImage, ReadError>) -> String {
        match r {
            Err(ReadError::Decode { reason }) => reason,
            Err(other) => panic!("unexpected error {other}"),
            Ok(_) => panic!("decoded what should have been refused"),
        }
    }

    #[test]
    fn good_jpeg_and_png_decode() {
        let limits = DecodeLimits::default();
        assert_eq!(
            decode_rgb(&jpeg_bytes(), &limits).unwrap().dimensions(),
            (64, 48)
        );
        let mut png = Vec::new();
        RgbImage::new(5, 7)
            .write_to(&mut Cursor::new(&mut png), ImageFormat::Png)
            .unwrap();
        assert_eq!(decode_rgb(&png, &limits).unwrap().dimensions(), (5, 7));
    }

    #[test]
    fn truncated_jpeg_is_refused() {
        let bytes = jpeg_bytes();
        let cut = &bytes[..bytes.len() * 2 / 3];
        assert!(reason(decode_rgb(cut, &DecodeLimits::default())).contains("truncated"));
    }

    #[test]
    fn empty_and_garbage_are_refused() {
        let limits = DecodeLimits::default();
        assert!(reason(decode_rgb(&[], &limits)).contains("empty"));
        assert!(reason(decode_rgb(b"hello, this is text", &limits)).contains("not an image"));
    }

    #[test]
    fn huge_dimensions_are_refused_before_decoding() {
        // A valid PNG header claiming 100000 x 100000 pixels, with no pixel data after it.
        let mut png = Vec::new();
        RgbImage::new(1, 1)
            .write_to(&mut Cursor::new(&mut png), ImageFormat::Png)
            .unwrap();
        // IHDR width and height live at bytes 16..24; the CRC is not checked before them.
        png[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        png[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let r = reason(decode_rgb(&png, &DecodeLimits::default()));
        assert!(
            r.contains("beyond the limit") || r.contains("header"),
            "{r}"
        );
    }
}
