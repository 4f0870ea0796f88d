//! The `xfeat` backend: XFeat (Potje et al., CVPR 2024) exported to ONNX.
//!
//! Input `image` `[1,1,H,W]` grey (H, W multiples of 32; scale does not matter, the network
//! starts with instance normalisation). Used outputs: `keypoint_logits` `[1,65,H/8,W/8]` (the
//! SuperPoint head layout, decoded by [`super::decode`]), `reliability` `[1,1,H/8,W/8]`
//! (multiplies the keypoint score, as XFeat's own recipe does) and `descriptors`
//! `[1,64,H/8,W/8]`. The model's `scores` output (the same heatmap, already decoded) is not
//! used: our decoder recomputes it, so both backends share one code path.

use std::path::Path;

use ort::session::SessionOutputs;

use super::decode::{decode, DecoderConfig, Features};
use super::outputs::dense_output;
use crate::Result;

/// Name of the model's input.
pub const INPUT: &str = "image";
/// Keypoint-logit output (SuperPoint layout).
pub const LOGITS: &str = "keypoint_logits";
/// Dense descriptor output.
pub const DESCRIPTORS: &str = "descriptors";
/// Reliability output.
pub const RELIABILITY: &str = "reliability";
/// Input sides must be multiples of this.
pub const MULTIPLE: usize = 32;
/// Descriptor length.
pub const DIM: usize = 64;

/// XFeat's recipe: 5x5 NMS, threshold 0.05, no border, top 4096.
pub fn decoder_preset() -> DecoderConfig {
    DecoderConfig::default()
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
    let desc = dense_output(outputs, DESCRIPTORS, Some(DIM), hc, wc, model)?;
    let rel = dense_output(outputs, RELIABILITY, Some(1), hc, wc, model)?;
    decode(&logits, &desc, Some(&rel), config, orig.0, orig.1)
}
