//! The `superpoint` backend: SuperPoint (DeTone et al., 2018), the paper's local feature.
//!
//! No weights ship with this project: users export their own model (see
//! `docs/ARCHITECTURE.md`, "Exporting SuperPoint to ONNX") with input `image` `[1,1,H,W]`
//! (grey in `[0, 1]`) and outputs `semi` `[1,65,H/8,W/8]` (raw logits) and `desc`
//! `[1,D,H/8,W/8]` (D = 256 for the original network; any D is accepted).

use std::path::Path;

use ort::session::SessionOutputs;

use super::decode::{decode, DecoderConfig, Features};
use super::outputs::dense_output;
use crate::Result;

/// Name of the model's input.
pub const INPUT: &str = "image";
/// Keypoint-logit output.
pub const LOGITS: &str = "semi";
/// Dense descriptor output.
pub const DESCRIPTORS: &str = "desc";
/// Input sides must be multiples of this.
pub const MULTIPLE: usize = 8;

/// SuperPoint's published settings (as in hloc's `superpoint_aachen`): NMS radius 4,
/// threshold 0.005, border 4, top 4096.
pub fn decoder_preset() -> DecoderConfig {
    DecoderConfig {
        nms_radius: 4,
        threshold: 0.005,
        border: 4,
        max_keypoints: Some(4096),
    }
}

/// Decodes the outputs of one run on a `net_w x net_h` input shown as `orig_w x orig_h`.
pub(crate) fn decode_outputs(
    outputs: &SessionOutputs<'_>,
    config: &DecoderConfig,
    net: (usize, usize),
    orig: (usize, usize),
    model: &Path,
) -> Result<Features> {
    let (hc, wc) = (net.1 / 8, net.0 / 8);
    let logits = dense_output(outputs, LOGITS, Some(65), hc, wc, model)?;
    let desc = dense_output(outputs, DESCRIPTORS, None, hc, wc, model)?;
    decode(&logits, &desc, None, config, orig.0, orig.1)
}
