//! BLAS threading. The matrices clarabel hands to BLAS/LAPACK here are 3..100 wide, where
//! OpenBLAS's threads cost far more than they bring: a 10x10 bounded-real-lemma solve took
//! 28 ms with the default threads and 9 ms with one (2-core machine under load). Unless the
//! user chose a thread count (`OPENBLAS_NUM_THREADS` / `OMP_NUM_THREADS`), the first solve
//! pins OpenBLAS to one thread.

pub(crate) fn single_threaded() {
    #[cfg(eha_openblas)]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            let chosen = std::env::var_os("OPENBLAS_NUM_THREADS").is_some()
                || std::env::var_os("OMP_NUM_THREADS").is_some();
            if !chosen {
                unsafe extern "C" {
                    fn openblas_set_num_threads(n: std::ffi::c_int);
                }
                // SAFETY: OpenBLAS's setter of its global thread count; no pointers, any
                // positive count is valid, and it runs once before this crate's BLAS calls.
                unsafe { openblas_set_num_threads(1) }
            }
        });
    }
}
