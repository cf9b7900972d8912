//! The counting allocator installed as this test crate's global allocator.

use eha_test_support::{CountingAllocator, count_allocations};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn alloc_alloc_zeroed_and_realloc_count_and_frees_do_not() {
    let (v, n) = count_allocations(|| std::hint::black_box(Vec::<u8>::with_capacity(16)));
    assert_eq!(n, 1);
    let (z, n) = count_allocations(|| std::hint::black_box(vec![0u64; 64]));
    assert_eq!(n, 1, "vec![0; n] goes through alloc_zeroed");
    let mut v = v;
    let ((), n) = count_allocations(|| {
        v.reserve_exact(4096);
        std::hint::black_box(&v);
    });
    assert_eq!(n, 1, "a growth is a realloc");
    let ((), n) = count_allocations(|| drop((v, z)));
    assert_eq!(n, 0, "frees are not counted");
}

#[test]
fn another_threads_allocations_are_not_counted() {
    let (worker, _) = count_allocations(|| {
        std::thread::spawn(|| {
            let (_, n) = count_allocations(|| std::hint::black_box(vec![1u8; 1 << 16]));
            n
        })
    });
    // The thread counts its own vector; the spawning thread's count (taken above) is not
    // affected by what the thread does after it started.
    let ((), here) = count_allocations(|| std::thread::sleep(std::time::Duration::from_millis(20)));
    assert_eq!(worker.join().unwrap(), 1);
    assert_eq!(here, 0);
}

#[test]
fn nothing_allocated_counts_zero() {
    let mut x = [0u64; 8];
    let ((), n) = count_allocations(|| x.iter_mut().for_each(|v| *v += 1));
    assert_eq!(n, 0);
}
