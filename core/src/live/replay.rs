//! PDR streamed into the fusion thread with the fixes of an observations file (`run
//! --observations`): each step goes to the fusion as PDR detects it, each fix just before the
//! first step later than it, as live.

use crate::fusion::{Fix, FusionConfig, FusionOutput, FusionThread, Method};
use crate::imu::ImuRecording;
use crate::pdr::{Pdr, PdrConfig};
use crate::Result;

/// Runs PDR over `recording` and fuses its steps with `fixes` (any order).
///
/// # Errors
/// A PDR config that does not suit the recording, or the fusion's error.
pub fn run_with_fixes(
    recording: &ImuRecording,
    pdr_config: &PdrConfig,
    fusion_config: &FusionConfig,
    methods: &[Method],
    record_log: bool,
    fixes: Vec<Fix>,
) -> Result<FusionOutput> {
    let mut pdr = Pdr::new(*pdr_config, recording.rate_hz, recording.has_gyro)?;
    let mut thread = FusionThread::spawn_with_fixes(fusion_config, methods, record_log, fixes)?;
    // A stopped fusion thread (send_step false) reports its error from finish().
    let mut running = true;
    for sample in &recording.samples {
        if let (Some(step), true) = (pdr.push(sample), running) {
            running = thread.send_step(step);
        }
    }
    for step in pdr.finish() {
        if running {
            running = thread.send_step(step);
        }
    }
    thread.finish()
}
