//! The PM QoS request: what it writes, and an error that names the device it could not open.

use os::pm_qos::{PmQosError, PmQosRequest};

#[test]
fn a_pm_qos_request_writes_the_bound_and_names_a_missing_device() {
    let path = std::env::temp_dir().join(format!("pm-qos-{}", std::process::id()));
    std::fs::write(&path, b"").unwrap();
    let request = PmQosRequest::hold(&path, 7).expect("a writable file");
    assert_eq!(request.latency_us, 7);
    // The device reads a native-endian u32.
    assert_eq!(std::fs::read(&path).unwrap(), 7u32.to_ne_bytes());
    drop(request);
    std::fs::remove_file(&path).unwrap();
    let missing = std::path::Path::new("/nonexistent/cpu_dma_latency");
    let err = PmQosRequest::hold(missing, 0).unwrap_err();
    assert!(matches!(err, PmQosError { .. }), "{err:?}");
    assert!(
        err.to_string().contains("/nonexistent/cpu_dma_latency"),
        "{err}"
    );
}
