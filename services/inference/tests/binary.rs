//! Makes cargo build the `bilateral-inference` binary before the workspace's process tests run.

#[test]
fn the_binary_is_built() {
    let path = env!("CARGO_BIN_EXE_bilateral-inference");
    assert!(std::path::Path::new(path).is_file(), "{path}");
}
