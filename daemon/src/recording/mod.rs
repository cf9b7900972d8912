//! (being written: recording formats)
