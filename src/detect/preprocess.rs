//! Builds the detector's input tensor from an image region: crop, resize, pad, BGR planar f32.

use super::TensorShape;
use crate::geom::Box2;
use fast_image_resize as fr;
use image::RgbImage;

/// YOLOX's padding value.
pub const PAD: f32 = 114.0;

/// A crop of the image and where it lands in a detector tensor: `[x0, x0 + width) x
/// [y0, y0 + height)` resized to `resized` (width, height), pasted top-left into a tensor of
/// `tensor`, the rest padded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Crop {
    pub x0: u32,
    pub y0: u32,
    pub width: u32,
    pub height: u32,
    pub resized: (u32, u32),
    pub tensor: TensorShape,
}

/// Reusable buffers so steady-state frames allocate nothing here.
#[derive(Default)]
pub struct Preprocessor {
    resizer: Option<fr::Resizer>,
    scratch: Vec<u8>,
    pub tensor: Vec<f32>,
}

impl Preprocessor {
    /// Fills `self.tensor` (3 x height x width of `crop.tensor`, BGR, 0-255) with `crop` of
    /// `img`, padded with 114.
    pub fn fill(&mut self, img: &RgbImage, crop: &Crop) {
        let (tensor_w, tensor_h) = (crop.tensor.width, crop.tensor.height);
        let plane = tensor_w * tensor_h;
        if plane == 0 {
            self.tensor.clear();
            return;
        }
        let (rows, stride, w, h) = picture(&mut self.scratch, &mut self.resizer, img, crop);
        // Only what the picture leaves uncovered is padded: the right of its rows, the rows
        // below it (writing 114 everywhere first was a third of this function's time).
        self.tensor.truncate(3 * plane);
        self.tensor.resize(3 * plane, PAD);
        for p in self.tensor.chunks_exact_mut(plane) {
            for row in p.chunks_exact_mut(tensor_w).take(h) {
                row[w..].fill(PAD);
            }
            p[h * tensor_w..].fill(PAD);
        }
        to_planes(&mut self.tensor, tensor_w, 0, rows, stride, (w, h));
    }

    /// Starts a canvas of `shape` in `self.tensor`, all padding, for `paste`.
    pub fn canvas(&mut self, shape: TensorShape) {
        self.tensor.clear();
        self.tensor.resize(3 * shape.pixels(), PAD);
    }

    /// Pastes `crop` of `img`, resized as `fill` would, into the canvas `canvas` (started by
    /// `Preprocessor::canvas`) with its top-left corner at column `x`; the crop's own tensor
    /// must lie inside the canvas.
    pub fn paste(&mut self, img: &RgbImage, crop: &Crop, canvas: TensorShape, x: usize) {
        debug_assert!(x + crop.tensor.width <= canvas.width && crop.tensor.height <= canvas.height);
        let (rows, stride, w, h) = picture(&mut self.scratch, &mut self.resizer, img, crop);
        to_planes(&mut self.tensor, canvas.width, x, rows, stride, (w, h));
    }
}

/// The rows of RGB bytes `crop` puts in its tensor: the image itself at scale 1, a resized copy
/// in `scratch` otherwise; with their stride in bytes and the picture's width and height.
fn picture<'a>(
    scratch: &'a mut Vec<u8>,
    resizer: &mut Option<fr::Resizer>,
    img: &'a RgbImage,
    crop: &Crop,
) -> (&'a [u8], usize, usize, usize) {
    let Crop {
        x0,
        y0,
        width: crop_w,
        height: crop_h,
        resized: (dst_w, dst_h),
        tensor,
    } = *crop;
    let iw = img.width() as usize;
    let (dst_w, dst_h) = (
        dst_w.min(tensor.width as u32),
        dst_h.min(tensor.height as u32),
    );
    if dst_w == crop_w && dst_h == crop_h {
        (
            &img.as_raw()[(y0 as usize * iw + x0 as usize) * 3..],
            iw * 3,
            crop_w as usize,
            crop_h as usize,
        )
    } else {
        resize_into(scratch, resizer, img, crop, (dst_w, dst_h));
        (
            &scratch[..],
            dst_w as usize * 3,
            dst_w as usize,
            dst_h as usize,
        )
    }
}

/// `crop` of `img` resized to `dst` (width, height) into `scratch` (RGB bytes), bilinear.
fn resize_into(
    scratch: &mut Vec<u8>,
    resizer: &mut Option<fr::Resizer>,
    img: &RgbImage,
    crop: &Crop,
    (dst_w, dst_h): (u32, u32),
) {
    let (iw, src) = (img.width(), img.as_raw());
    let (x0, y0, crop_w, crop_h) = (crop.x0, crop.y0, crop.width, crop.height);
    let src_view = fr::images::ImageRef::new(iw, img.height(), src, fr::PixelType::U8x3)
        .expect("image buffer matches its dimensions");
    scratch.clear();
    scratch.resize(dst_w as usize * dst_h as usize * 3, 0);
    let mut dst = fr::images::Image::from_slice_u8(dst_w, dst_h, scratch, fr::PixelType::U8x3)
        .expect("scratch sized for the destination");
    let opts = fr::ResizeOptions::new()
        .crop(x0 as f64, y0 as f64, crop_w as f64, crop_h as f64)
        .resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Bilinear));
    resizer
        .get_or_insert_with(fr::Resizer::new)
        .resize(&src_view, &mut dst, &opts)
        .expect("same pixel type on both sides");
}

/// Copies `h` rows of `w` RGB pixels, `stride` bytes apart, into the tensor's B, G and R
/// planes (`tensor_w` wide), from the top row at column `x`.
fn to_planes(
    tensor: &mut [f32],
    tensor_w: usize,
    x: usize,
    rows: &[u8],
    stride: usize,
    (w, h): (usize, usize),
) {
    let plane = tensor.len() / 3;
    let (b_plane, rest) = tensor.split_at_mut(plane);
    let (g_plane, r_plane) = rest.split_at_mut(plane);
    for y in 0..h {
        let row = &rows[y * stride..y * stride + w * 3];
        let o = y * tensor_w + x;
        for (i, px) in row.chunks_exact(3).enumerate() {
            r_plane[o + i] = px[0] as f32;
            g_plane[o + i] = px[1] as f32;
            b_plane[o + i] = px[2] as f32;
        }
    }
}

impl Preprocessor {
    /// Mirrors the picture `fill` put in `self.tensor` left to right (the padding stays right
    /// and below): the input of a flip pass. A box `[x1, x2]` found in it is `[w - x2, w - x1]`
    /// in the unmirrored tensor, `w` the picture's width (`Crop::unmirrored`).
    pub fn mirror(&mut self, crop: &Crop) {
        let (tw, th) = (crop.tensor.width, crop.tensor.height);
        let w = crop.picture_width();
        let h = (crop.resized.1 as usize).min(th);
        for plane in self.tensor.chunks_exact_mut(tw * th) {
            for row in plane.chunks_exact_mut(tw).take(h) {
                row[..w].reverse();
            }
        }
    }
}

impl Crop {
    /// Width of the resized picture inside the tensor (the rest is padding).
    pub fn picture_width(&self) -> usize {
        (self.resized.0 as usize).min(self.tensor.width)
    }

    /// A box found in the mirrored tensor (`Preprocessor::mirror`), in the unmirrored one.
    pub fn unmirrored(&self, b: &Box2) -> Box2 {
        let w = self.picture_width() as f32;
        Box2::new(w - b.x2, b.y1, w - b.x1, b.y2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `[x0, x0 + width) x [y0, y0 + height)` resized to `resized`, in a 32 x 32 tensor.
    fn crop(x0: u32, y0: u32, width: u32, height: u32, resized: (u32, u32)) -> Crop {
        Crop {
            x0,
            y0,
            width,
            height,
            resized,
            tensor: TensorShape {
                width: 32,
                height: 32,
            },
        }
    }

    #[test]
    fn crops_pads_and_swaps_to_bgr() {
        let mut img = RgbImage::new(8, 6);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([x as u8, y as u8, 200]);
        }
        let mut pre = Preprocessor::default();
        pre.fill(&img, &crop(2, 1, 4, 3, (4, 3)));
        let t = &pre.tensor;
        let plane = 32 * 32;
        // B, G, R planes; pixel (0,0) of the tensor is image pixel (2,1).
        assert_eq!(t[0], 200.0);
        assert_eq!(t[plane], 1.0);
        assert_eq!(t[2 * plane], 2.0);
        assert_eq!(t[2 * plane + 3], 5.0); // x = 2 + 3
        assert_eq!(t[2 * plane + 4], PAD); // right of the crop
        assert_eq!(t[3 * 32], PAD); // below the crop

        // Mirrored: tensor x = 0 is the crop's right column (image x = 5), padding unmoved.
        pre.fill(&img, &crop(2, 1, 4, 3, (4, 3)));
        pre.mirror(&crop(2, 1, 4, 3, (4, 3)));
        assert_eq!(pre.tensor[2 * plane], 5.0);
        assert_eq!(pre.tensor[2 * plane + 3], 2.0);
        assert_eq!(pre.tensor[2 * plane + 4], PAD);
        assert_eq!(pre.tensor[plane + 32], 2.0); // G of row 1 is image y = 2
                                                 // A box over mirrored tensor columns 0-1 (image x 5, 4) is over columns 2-3 unmirrored.
        let b = crop(2, 1, 4, 3, (4, 3)).unmirrored(&Box2::new(0.0, 0.0, 2.0, 3.0));
        assert_eq!(b, Box2::new(2.0, 0.0, 4.0, 3.0));

        // The mirror of a crop is the same crop of the mirrored image (8 - 2 - 4 = 2).
        pre.fill(&img, &crop(2, 1, 4, 3, (8, 6)));
        pre.mirror(&crop(2, 1, 4, 3, (8, 6)));
        let mirrored = pre.tensor.clone();
        let flipped = image::imageops::flip_horizontal(&img);
        pre.fill(&flipped, &crop(2, 1, 4, 3, (8, 6)));
        assert_eq!(mirrored, pre.tensor);

        // 2x upscale of a flat image stays flat.
        let flat = RgbImage::from_pixel(8, 6, image::Rgb([10, 20, 30]));
        pre.fill(&flat, &crop(0, 0, 8, 6, (16, 12)));
        assert_eq!(pre.tensor[15 + 11 * 32], 30.0);
        assert_eq!(pre.tensor[16], PAD);

        // Reused for a smaller picture, and after a larger tensor, the buffer holds padding
        // wherever the new picture does not reach.
        pre.fill(&img, &crop(2, 1, 4, 3, (4, 3)));
        assert_eq!(pre.tensor.len(), 3 * plane);
        assert_eq!(pre.tensor[2 * plane + 5], PAD); // was the flat picture's
        assert_eq!(pre.tensor[2 * plane + 4 * 32], PAD); // row 4, was the flat picture's
        let in_tensor = |width, height, c: Crop| Crop {
            tensor: TensorShape { width, height },
            ..c
        };
        pre.fill(&flat, &in_tensor(64, 32, crop(0, 0, 8, 6, (64, 12))));
        pre.fill(&img, &crop(2, 1, 4, 3, (4, 3)));
        assert_eq!(pre.tensor.len(), 3 * plane);
        let pads = |t: &[f32]| t.iter().filter(|&&v| v == PAD).count();
        assert_eq!(pads(&pre.tensor), 3 * (plane - 4 * 3));
        // A tensor of no pixels is an empty buffer, not a panic.
        pre.fill(&img, &in_tensor(0, 32, crop(2, 1, 4, 3, (4, 3))));
        assert!(pre.tensor.is_empty());
    }

    /// Two crops pasted side by side: each holds what `fill` gives it alone, at its column;
    /// the gutter and the shorter crop's rows below are padding.
    #[test]
    fn pastes_crops_side_by_side_as_fill_would_alone() {
        let mut img = RgbImage::new(40, 20);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([x as u8, y as u8, 7]);
        }
        let (a, b) = (crop(3, 2, 10, 10, (20, 20)), crop(20, 4, 5, 3, (5, 3)));
        let canvas = TensorShape {
            width: 96,
            height: 32,
        };
        let mut pre = Preprocessor::default();
        pre.canvas(canvas);
        pre.paste(&img, &a, canvas, 0);
        pre.paste(&img, &b, canvas, 64);
        let packed = pre.tensor.clone();
        let at = |t: &[f32], w: usize, c: usize, x: usize, y: usize| t[c * w * 32 + y * w + x];
        for (crop, x0) in [(a, 0), (b, 64)] {
            pre.fill(&img, &crop);
            for c in 0..3 {
                for y in 0..32 {
                    for x in 0..32 {
                        assert_eq!(at(&packed, 96, c, x0 + x, y), at(&pre.tensor, 32, c, x, y));
                    }
                }
            }
        }
        // The gutter, columns 32-63, is padding in every plane.
        assert!((0..3).all(|c| (0..32).all(|y| (32..64).all(|x| at(&packed, 96, c, x, y) == PAD))));
        // b at scale 1: tensor (64, 0) is image pixel (20, 4), R plane = x, G plane = y.
        assert_eq!(at(&packed, 96, 2, 64, 0), 20.0);
        assert_eq!(at(&packed, 96, 1, 64, 0), 4.0);
        assert_eq!(at(&packed, 96, 0, 64, 0), 7.0);
    }
}
