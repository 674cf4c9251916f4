//! Safe Rust layer over Debian's MuJoCo 2.2.2.

pub mod ffi;
