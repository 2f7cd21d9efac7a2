//! The gRPC rollout service. Not built yet: see the README's status section.

fn main() {
    eprintln!(
        "server: the gRPC rollout service is not implemented yet; \
         `make train` runs the dynamics demo (`sim-demo`) instead"
    );
    std::process::exit(2);
}
