//! Compiles proto/rollout/v1/rollout.proto with protox (a Rust protobuf compiler, so no system
//! `protoc` is needed), generates the prost messages and the tonic client and server, and writes
//! the file descriptor set that the reflection service serves.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../proto");
    let file = root.join("rollout/v1/rollout.proto");
    println!("cargo:rerun-if-changed={}", file.display());

    let fds = protox::compile([&file], [&root])?;
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    let bytes = prost::Message::encode_to_vec(&fds);
    std::fs::write(out_dir.join("rollout_v1_descriptor.bin"), bytes)?;

    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .bytes(".rollout.v1.Tensor.data")
        .compile_fds(fds)?;
    Ok(())
}
