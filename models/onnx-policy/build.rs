//! Compiles the vendored `proto/onnx.proto` into Rust types (module `onnx::proto`) with protox,
//! a pure-Rust protobuf compiler, so no system `protoc` is needed.

fn main() {
    let proto = "proto/onnx.proto";
    println!("cargo:rerun-if-changed={proto}");
    println!("cargo:rerun-if-changed=build.rs");
    let fds = match protox::compile([proto], ["proto"]) {
        Ok(fds) => fds,
        Err(e) => panic!("compiling {proto} with protox: {e}"),
    };
    if let Err(e) = prost_build::Config::new().compile_fds(fds) {
        panic!("generating Rust code for {proto}: {e}");
    }
}
