//! What the benchmarks that spawn a daemon share.

use std::path::PathBuf;
use std::process::Command;

/// The `mimicd` built beside this benchmark (`target/<profile>/mimicd`), building the release
/// one when it is missing.
pub fn mimicd() -> PathBuf {
    let exe = std::env::current_exe().expect("benchmark executable path");
    // target/<profile>/deps/<bench> → target/<profile>
    let dir = exe.parent().and_then(|p| p.parent()).expect("target dir");
    let mimicd = dir.join("mimicd");
    if !mimicd.exists() {
        let st = Command::new(env!("CARGO"))
            .args([
                "build",
                "--release",
                "-p",
                "mimic-daemon",
                "--bin",
                "mimicd",
            ])
            .status();
        assert!(st.is_ok_and(|s| s.success()), "could not build mimicd");
    }
    mimicd
}
