use crate::error::{Error, Result};
use image::{ImageFormat, ImageReader, RgbImage};
use std::io::Cursor;

/// Decodes a PNG or JPEG into 8-bit RGB. The size in the header is checked against
/// `max_pixels` before any pixel is decoded, and the decoder's own allocation limit is set too,
/// so a small file that claims a huge image (a decompression bomb) is refused cheaply.
pub fn decode_image(bytes: &[u8], max_pixels: u64) -> Result<RgbImage> {
    let (format, w, h) = image_header(bytes, max_pixels)?;
    let pixels = w as u64 * h as u64;
    let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(w);
    limits.max_image_height = Some(h);
    // Decoded RGBA16 is the worst case the decoder may allocate (8 bytes a pixel) plus slack.
    limits.max_alloc = Some(pixels * 8 + (1 << 20));
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| Error::invalid("image", format!("cannot decode {format:?}: {e}")))?;
    Ok(img.into_rgb8())
}

/// Format and size from the header alone (microseconds), with the checks of `decode_image`
/// that need no pixel: signature, PNG/JPEG, non-zero size, pixel limit.
pub fn image_header(bytes: &[u8], max_pixels: u64) -> Result<(ImageFormat, u32, u32)> {
    if bytes.is_empty() {
        return Err(Error::invalid("image", "empty image (0 bytes)"));
    }
    let format = image::guess_format(bytes)
        .map_err(|_| Error::invalid("image", "not a PNG or JPEG (unrecognised signature)"))?;
    if !matches!(format, ImageFormat::Png | ImageFormat::Jpeg) {
        return Err(Error::invalid(
            "image",
            format!("unsupported format {format:?}: send PNG or JPEG"),
        ));
    }
    let (w, h) = ImageReader::with_format(Cursor::new(bytes), format)
        .into_dimensions()
        .map_err(|e| Error::invalid("image", format!("unreadable {format:?} header: {e}")))?;
    let pixels = w as u64 * h as u64;
    if w == 0 || h == 0 {
        return Err(Error::invalid("image", format!("zero-size image {w}x{h}")));
    }
    if pixels > max_pixels {
        return Err(Error::too_large(
            "image",
            format!("{w}x{h} = {pixels} pixels"),
            max_pixels,
        ));
    }
    Ok((format, w, h))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(w: u32, h: u32) -> Vec<u8> {
        let img = RgbImage::from_pixel(w, h, image::Rgb([10, 20, 30]));
        let mut out = Vec::new();
        img.write_to(&mut Cursor::new(&mut out), ImageFormat::Png)
            .unwrap();
        out
    }

    #[test]
    fn decodes_and_refuses() {
        let ok = decode_image(&png(8, 4), 100).unwrap();
        assert_eq!(ok.dimensions(), (8, 4));
        assert_eq!(ok.get_pixel(3, 2).0, [10, 20, 30]);

        let e = decode_image(&png(20, 10), 100).unwrap_err();
        assert!(matches!(e, Error::TooLarge { limit: 100, .. }), "{e}");
        assert!(decode_image(b"hello world, not an image", 100)
            .unwrap_err()
            .to_string()
            .contains("not a PNG or JPEG"));
        assert!(decode_image(&[], 100)
            .unwrap_err()
            .to_string()
            .contains("empty"));
        // A truncated PNG: the header is there, the data is not.
        let p = png(8, 4);
        let e = decode_image(&p[..40], 100).unwrap_err();
        assert!(e.to_string().starts_with("image:"), "{e}");
    }

    #[test]
    fn bomb_header_is_refused_without_decoding() {
        // A valid PNG signature and IHDR claiming 100000 x 100000 pixels, and nothing else.
        let mut p = png(1, 1);
        p[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        p[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let e = decode_image(&p, 16_000_000).unwrap_err();
        assert!(
            matches!(e, Error::TooLarge { .. }) || e.to_string().contains("header"),
            "{e}"
        );
    }
}
