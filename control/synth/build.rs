//! clarabel's semidefinite cone calls BLAS and LAPACK through the `blas`/`lapack` FFI crates;
//! the workspace enables clarabel's `blas-src`/`lapack-src` features without a bundled backend,
//! so the symbols come from the system OpenBLAS, which also carries LAPACK
//! (Debian/Ubuntu: `apt-get install libopenblas-dev`). `EHA_BLAS_LIB` names another library
//! (e.g. `blas` plus a separate `lapack` via `EHA_LAPACK_LIB`), `EHA_BLAS_DIR` adds search paths
//! (colon-separated; Debian's reference libraries live in `.../blas` and `.../lapack`).

fn main() {
    println!("cargo:rerun-if-env-changed=EHA_BLAS_LIB");
    println!("cargo:rerun-if-env-changed=EHA_LAPACK_LIB");
    println!("cargo:rerun-if-env-changed=EHA_BLAS_DIR");
    if let Ok(dirs) = std::env::var("EHA_BLAS_DIR") {
        for dir in dirs.split(':').filter(|d| !d.is_empty()) {
            println!("cargo:rustc-link-search=native={dir}");
        }
    }
    let blas = std::env::var("EHA_BLAS_LIB").unwrap_or_else(|_| "openblas".to_owned());
    println!("cargo:rustc-link-lib={blas}");
    // With OpenBLAS the crate pins BLAS to one thread (src/lmi/blas.rs).
    println!("cargo:rustc-check-cfg=cfg(eha_openblas)");
    if blas == "openblas" {
        println!("cargo:rustc-cfg=eha_openblas");
    }
    if let Ok(lapack) = std::env::var("EHA_LAPACK_LIB") {
        println!("cargo:rustc-link-lib={lapack}");
    }
}
