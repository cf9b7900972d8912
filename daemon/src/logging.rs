//! (being written: logging setup)
