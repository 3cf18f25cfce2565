//! A PM QoS request on the CPUs' wake-up latency (`/dev/cpu_dma_latency`): while it is held, the
//! kernel keeps idle CPUs out of idle states slower to leave than the requested latency (0: they
//! poll). The kernel drops the request when the file is closed, also when the process dies.

use std::io::{Read, Write};
use std::path::Path;

/// The kernel's PM QoS device for CPU wake-up latency.
pub const DEVICE: &str = "/dev/cpu_dma_latency";

/// A held request; dropping it withdraws it.
#[derive(Debug)]
pub struct CpuLatencyRequest {
    _file: std::fs::File,
    latency_us: i32,
}

impl CpuLatencyRequest {
    /// Requests at most `latency_us` of wake-up latency from [`DEVICE`].
    pub fn hold(latency_us: i32) -> std::io::Result<Self> {
        Self::hold_at(Path::new(DEVICE), latency_us)
    }

    /// The same on `device` (the kernel's ABI: a native-endian i32, kept while the file is open).
    pub fn hold_at(device: &Path, latency_us: i32) -> std::io::Result<Self> {
        let mut file = std::fs::OpenOptions::new().write(true).open(device)?;
        file.write_all(&latency_us.to_ne_bytes())?;
        Ok(Self { _file: file, latency_us })
    }

    pub fn latency_us(&self) -> i32 {
        self.latency_us
    }
}

/// The latency every request together asks for now (the kernel's answer to a read of
/// [`DEVICE`]; a large value when nobody asks).
pub fn effective_us() -> std::io::Result<i32> {
    let mut bytes = [0u8; 4];
    std::fs::File::open(DEVICE)?.read_exact(&mut bytes)?;
    Ok(i32::from_ne_bytes(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_writes_the_kernel_abi_and_holds_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let dev = dir.path().join("cpu_dma_latency");
        std::fs::write(&dev, b"").unwrap();
        let req = CpuLatencyRequest::hold_at(&dev, 25).unwrap();
        assert_eq!(req.latency_us(), 25);
        assert_eq!(std::fs::read(&dev).unwrap(), 25i32.to_ne_bytes());
        let missing = CpuLatencyRequest::hold_at(&dir.path().join("absent"), 0).unwrap_err();
        assert_eq!(missing.kind(), std::io::ErrorKind::NotFound);
    }

    /// On the real device: where this process may write it (root), the kernel applies a request
    /// while it is held and withdraws it on drop; elsewhere the error is a permission error.
    #[test]
    fn the_kernel_applies_and_withdraws_a_request() {
        if !Path::new(DEVICE).exists() {
            return; // not a Linux with PM QoS: nothing to check
        }
        let denied = |e: std::io::Error| assert_eq!(e.kind(), std::io::ErrorKind::PermissionDenied, "{e}");
        let before = match effective_us() {
            Ok(us) => us,
            Err(e) => return denied(e), // not root: the device is neither readable nor writable
        };
        match CpuLatencyRequest::hold(0) {
            Ok(req) => {
                assert_eq!(effective_us().unwrap(), 0);
                drop(req);
                // Back to what it was, unless another holder (a transport test running beside
                // this one, a pipeline on this machine) asks for 0 too.
                let after = effective_us().unwrap();
                assert!(after == before || after == 0, "before {before}, after {after}");
            }
            Err(e) => denied(e),
        }
    }
}
