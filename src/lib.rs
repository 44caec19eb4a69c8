//! ryolo: LiDAR-guided R-YOLO. Segment a LiDAR scan into object clusters without a neural net,
//! project them into the camera image, run YOLOX on at most a few merged regions, and fuse the
//! detections with the clusters into classified 3D objects and per-point labels.
//!
//! `api` (result types) needs nothing but serde; the pipeline is behind the `engine` feature,
//! the front ends behind `server`, the client SDK behind `client`.

pub mod api;
pub mod class;
pub mod error;
pub mod geom;
pub mod params;

#[cfg(feature = "engine")]
pub mod detect;
#[cfg(feature = "engine")]
pub mod eval;
#[cfg(feature = "engine")]
pub mod frame;
#[cfg(feature = "engine")]
pub mod fuse;
#[cfg(feature = "engine")]
pub mod pipeline;
#[cfg(feature = "engine")]
pub mod project;
#[cfg(feature = "engine")]
pub mod render;
#[cfg(feature = "engine")]
pub mod roi;
#[cfg(feature = "engine")]
pub mod segment;
#[cfg(feature = "engine")]
pub mod track;

#[cfg(feature = "client")]
pub mod client;
#[cfg(feature = "server")]
#[doc(hidden)]
pub mod fuzzing;
#[cfg(all(feature = "engine", feature = "client"))]
pub mod label;
#[cfg(feature = "server")]
pub mod server;

pub use error::{Error, Result};

/// Types and stubs generated from `proto/ryolo/v1/ryolo.proto`.
pub mod proto {
    tonic::include_proto!("ryolo.v1");
    /// Encoded descriptor set, for gRPC server reflection.
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        include_bytes!(concat!(env!("OUT_DIR"), "/ryolo_descriptor.bin"));
}
