//! Names no other test uses.

use std::sync::atomic::{AtomicU32, Ordering};

/// An iceoryx2 instance name (also usable as a scratch directory name) that no other test of
/// this process, and no concurrent test run, uses: `t<pid>-<tag>-<n>`. `tag` says which test
/// made it (it shows in the simulator's and the daemon's messages); it must keep to the
/// instance alphabet (A-Z a-z 0-9 `_` `-`) and the whole name to 64 characters.
pub fn unique_instance(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    let name = format!(
        "t{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    );
    assert!(
        name.len() <= 64
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-'),
        "instance name {name:?}: the tag {tag:?} must be short and in A-Z a-z 0-9 _ -"
    );
    name
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_differ_and_keep_to_the_alphabet() {
        let (a, b) = (unique_instance("x_y-z"), unique_instance("x_y-z"));
        assert_ne!(a, b);
        assert!(
            a.starts_with(&format!("t{}-x_y-z-", std::process::id())),
            "{a}"
        );
    }

    #[test]
    #[should_panic(expected = "must be short")]
    fn a_tag_outside_the_alphabet_is_refused() {
        unique_instance("a/b");
    }
}
