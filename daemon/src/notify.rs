//! (being written: sd_notify)
