//! The error of every backend call, and the checks that both GPU backends and the modules driving
//! them make before touching the device. Its own module so that the modules the [`crate::Backend`]
//! trait's signatures carry (`resident`, `query`, `stream`) can name it without importing the trait's
//! module (`backend` re-exports everything here).

use crate::config::KernelConfig;
use crate::layout::FrameUniform;
use crate::packed::WorldVariant;

#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("no suitable device: {0}")]
    NoDevice(String),
    #[error("kernel `{kernel}` failed to build:\n{log}")]
    Build { kernel: String, log: String },
    #[error(transparent)]
    Pack(#[from] crate::packed::PackError),
    #[error("frame does not match kernel variant `{0}`")]
    VariantMismatch(String),
    #[error("no world uploaded")]
    NoWorld,
    #[error("invalid input: {0}")]
    Invalid(String),
    #[error("the {backend} backend cannot {what}")]
    Unsupported {
        backend: &'static str,
        what: &'static str,
    },
    #[error("{backend} device error: {message}")]
    Device {
        backend: &'static str,
        message: String,
    },
}

/// `Err(VariantMismatch)` unless kernel variant `kernel` may run `frame` ([`KernelConfig::accepts`]):
/// the first check of every backend's render, display and query calls.
pub fn check_variant(kernel: KernelConfig, frame: &FrameUniform) -> Result<(), BackendError> {
    if !kernel.accepts(frame) {
        return Err(BackendError::VariantMismatch(kernel.label()));
    }
    Ok(())
}

/// `Err` naming `backend` for a sparsely stored world: the resident edit and fetch paths of the GPU
/// backends address dense slots.
pub fn refuse_sparse(backend: &'static str, world: WorldVariant) -> Result<(), BackendError> {
    if world.sparse {
        return Err(BackendError::Unsupported {
            backend,
            what: "edit or fetch chunks of a sparsely stored world on the device (edit the host \
                   world and upload it again)",
        });
    }
    Ok(())
}
