//! (being written: the safety supervisor)
