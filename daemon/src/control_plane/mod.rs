//! (being written: the tokio Unix-socket control plane)
