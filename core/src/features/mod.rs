//! Local features through ONNX Runtime: keypoints and descriptors from learned networks,
//! matching, and two-view geometric verification.
//!
//! - [`runtime`]: loads ONNX Runtime once (`ORT_DYLIB_PATH`), opens sessions, hashes models.
//! - [`image`]: the grey `f32` image type and PNG/JPEG loading.
//! - [`decode`]: the one decoder for SuperPoint-style heads (logits + dense descriptors).
//! - [`xfeat`], [`superpoint`]: the backends (input/output names, presets).
//! - [`extractor`]: the backend chosen by name ([`FeatureKind`]), [`Extractor`].
//! - [`matching`]: brute-force nearest neighbours with mutual check and ratio test, presets.
//! - [`lighterglue`]: XFeat's learned matcher (LightGlue) through ONNX Runtime.
//! - [`verify`]: fundamental / essential matrix RANSAC (OpenCV) and known-pose epipolar checks.
//!
//! Keypoints are in the original image's pixels with COLMAP's convention: the centre of the
//! top-left pixel is `(0.5, 0.5)`.

pub mod decode;
pub mod extractor;
pub mod image;
pub mod lighterglue;
pub mod matching;
mod outputs;
pub mod runtime;
pub mod superpoint;
pub mod verify;
pub mod xfeat;

pub use decode::{DecoderConfig, Features, Keypoint};
pub use extractor::{Extractor, ExtractorConfig, FeatureKind, LocalFeatures, ModelInfo};
pub use image::GrayImage;
pub use matching::{match_features, Match, MatchConfig};
pub use verify::{verify_essential, verify_fundamental, Verification, VerifyConfig};
