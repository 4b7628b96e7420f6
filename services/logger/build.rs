//! Compiles `proto/episode.proto` with protox (a pure-Rust protobuf compiler, no system
//! `protoc`) into Rust types and into the FileDescriptorSet each episode file carries as the
//! schema of its channels.

use prost::Message;

fn main() {
    let proto = "proto/episode.proto";
    println!("cargo:rerun-if-changed={proto}");
    println!("cargo:rerun-if-changed=build.rs");
    let fds = match protox::compile([proto], ["proto"]) {
        Ok(fds) => fds,
        Err(e) => panic!("compiling {proto} with protox: {e}"),
    };
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    // The schema stored in the files: the file's descriptor without source positions.
    let mut schema = fds.clone();
    for f in &mut schema.file {
        f.source_code_info = None;
    }
    std::fs::write(out.join("episode_descriptor.bin"), schema.encode_to_vec())
        .expect("writing the descriptor set");
    if let Err(e) = prost_build::Config::new().compile_fds(fds) {
        panic!("generating Rust code for {proto}: {e}");
    }
}
