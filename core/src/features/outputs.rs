//! Reading named `f32` outputs of a session, with shape checks that name the model.

use std::path::Path;

use ort::session::SessionOutputs;

use super::decode::DenseMap;
use crate::{Error, Result};

/// The `[1, C, Hc, Wc]` output `name` as a `[C, Hc, Wc]` map, checking the batch of 1, the
/// channel count (when `channels` is given) and the grid size `hc x wc`.
///
/// # Errors
/// [`Error::Model`] naming `model` and the output when it is missing, not `f32`, or of the
/// wrong shape.
pub(crate) fn dense_output<'a>(
    outputs: &'a SessionOutputs<'_>,
    name: &str,
    channels: Option<usize>,
    hc: usize,
    wc: usize,
    model: &Path,
) -> Result<DenseMap<'a>> {
    let value = outputs
        .get(name)
        .ok_or_else(|| Error::model(model, format!("the model has no output `{name}`")))?;
    let (shape, data) = value
        .try_extract_tensor::<f32>()
        .map_err(|e| Error::model(model, format!("output `{name}` is not a float tensor: {e}")))?;
    let dims: Vec<i64> = shape.to_vec();
    let ok = dims.len() == 4
        && dims[0] == 1
        && channels.is_none_or(|c| dims[1] == c as i64)
        && dims[1] > 0
        && dims[2] == hc as i64
        && dims[3] == wc as i64;
    if !ok {
        let want_c = channels.map_or("C".to_string(), |c| c.to_string());
        return Err(Error::model(
            model,
            format!("output `{name}` has shape {dims:?}, expected [1, {want_c}, {hc}, {wc}]"),
        ));
    }
    DenseMap::new(dims[1] as usize, hc, wc, data)
        .map_err(|e| Error::model(model, format!("output `{name}`: {e}")))
}
