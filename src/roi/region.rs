//! A planned region: the crop of the image, its scale and the detector tensor it fills, and
//! the mapping of the detector's boxes back to the image.

use crate::api::{Box2, Look};
use crate::detect::preprocess::Crop;
use crate::detect::TensorShape;

/// A crop of the image and how it is fed to the detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedRegion {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
    pub scale: f32,
    /// The detector input: the resized crop pasted top-left, padded up to the stride.
    pub tensor: TensorShape,
    pub look: Look,
}

impl PlannedRegion {
    pub fn crop_w(&self) -> u32 {
        self.x1 - self.x0
    }
    pub fn crop_h(&self) -> u32 {
        self.y1 - self.y0
    }
    pub fn pixels(&self) -> usize {
        self.tensor.pixels()
    }

    /// The crop as an image box.
    pub fn crop_box(&self) -> Box2 {
        Box2::new(
            self.x0 as f32,
            self.y0 as f32,
            self.x1 as f32,
            self.y1 as f32,
        )
    }

    /// A crop of `[x0, x1) x [y0, y1)` at `scale`, tensor padded up to the stride.
    pub fn new(x0: u32, y0: u32, x1: u32, y1: u32, scale: f32, stride: u32) -> PlannedRegion {
        let up = |v: f32| ((v / stride as f32).ceil().max(1.0) as usize) * stride as usize;
        PlannedRegion {
            x0,
            y0,
            x1,
            y1,
            scale,
            tensor: TensorShape {
                width: up((x1 - x0) as f32 * scale),
                height: up((y1 - y0) as f32 * scale),
            },
            look: Look::Rois,
        }
    }

    /// The whole image at scale 1 (the `full-native` baseline).
    pub fn whole(width: u32, height: u32, stride: u32) -> PlannedRegion {
        PlannedRegion {
            look: Look::Whole,
            ..PlannedRegion::new(0, 0, width, height, 1.0, stride)
        }
    }

    /// The whole image letterboxed into `side x side` (the `full` baseline).
    pub fn letterbox(width: u32, height: u32, tensor: TensorShape) -> PlannedRegion {
        let scale = (tensor.width as f32 / width as f32).min(tensor.height as f32 / height as f32);
        PlannedRegion {
            x0: 0,
            y0: 0,
            x1: width,
            y1: height,
            scale,
            tensor,
            look: Look::Letterbox,
        }
    }

    /// Does the image box `b` reach within `tol` pixels of an edge of this crop that lies
    /// inside the `width x height` image (where the crop may have cut an object)?
    pub fn cuts(&self, b: &Box2, width: u32, height: u32, tol: f32) -> bool {
        let c = self.crop_box();
        (self.x0 > 0 && b.x1 <= c.x1 + tol)
            || (self.y0 > 0 && b.y1 <= c.y1 + tol)
            || (self.x1 < width && b.x2 >= c.x2 - tol)
            || (self.y1 < height && b.y2 >= c.y2 - tol)
    }

    /// Does this crop hold all of the image box `b`?
    pub fn holds(&self, b: &Box2) -> bool {
        b.covered_by(&self.crop_box()) >= 0.999
    }

    /// The same crop at `factor` times its scale.
    pub fn rescaled(&self, factor: f32, stride: u32) -> PlannedRegion {
        PlannedRegion {
            look: self.look,
            ..PlannedRegion::new(
                self.x0,
                self.y0,
                self.x1,
                self.y1,
                self.scale * factor,
                stride,
            )
        }
    }

    /// What the preprocessor cuts out of the image for this region.
    pub fn crop(&self) -> Crop {
        Crop {
            x0: self.x0,
            y0: self.y0,
            width: self.crop_w(),
            height: self.crop_h(),
            resized: self.resized(),
            tensor: self.tensor,
        }
    }

    /// A box in this region's tensor pixels, in image pixels.
    pub fn to_image(&self, b: &Box2) -> Box2 {
        b.unscale(self.scale, self.x0 as f32, self.y0 as f32)
    }

    /// The resized crop's size inside the tensor.
    pub fn resized(&self) -> (u32, u32) {
        let w = (self.crop_w() as f32 * self.scale).round() as u32;
        let h = (self.crop_h() as f32 * self.scale).round() as u32;
        (
            w.clamp(1, self.tensor.width as u32),
            h.clamp(1, self.tensor.height as u32),
        )
    }
}
