//! The benchmark's data and chain, shared by `../condition_vs_scipy.rs` and
//! `examples/profile_envelopes.rs` (which includes this file by path), so that profiling runs
//! what the benchmark times.

use emgpipe_condition::config::{BandPass, ConditionConfig, Envelope};
use emgpipe_condition::emg::EmgChain;
use emgpipe_filter::kernel::Kernel;

pub const RATE: f64 = 2000.0;

/// `channels` channels of synthetic EMG: white noise in bursts at 0.5 Hz, 50 Hz hum, a slow
/// offset drift (the same seeds every run).
pub fn synthetic_emg(channels: usize, samples: usize) -> Vec<Vec<f64>> {
    (0..channels)
        .map(|c| {
            let mut seed = 0x5eed + c as u64;
            (0..samples)
                .map(|k| {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let noise = (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                    let t = k as f64 / RATE;
                    let burst = 0.2 + (std::f64::consts::PI * 0.5 * t).sin().powi(2);
                    1e-3 * (burst * noise + 0.05 * (100.0 * std::f64::consts::PI * t).sin())
                        + 1e-4 * (0.1 * t).sin()
                })
                .collect()
        })
        .collect()
}

/// The lane kernel to time: `EMGPIPE_LANES_KERNEL` (`avx512`, `avx`, `portable`), else the
/// CPU's widest.
pub fn kernel() -> Kernel {
    Kernel::from_env().unwrap_or_else(|e| panic!("{e}"))
}

/// Mean removal, 20–450 Hz 4th-order band-pass, rectification, 6 Hz 4th-order envelope: the
/// chain `benches/condition_scipy.py` runs, with [`kernel`].
pub fn chain() -> EmgChain {
    let config = ConditionConfig {
        band_pass: BandPass {
            low_hz: 20.0,
            high_hz: 450.0,
            order: 4,
        },
        notch: None,
        envelope: Envelope::LowPass {
            cutoff_hz: 6.0,
            order: 4,
        },
        clamp_envelope_at_zero: false,
        ..ConditionConfig::default()
    };
    EmgChain::design(&config, RATE, None)
        .expect("the benchmark's chain designs")
        .with_kernel(kernel())
}
