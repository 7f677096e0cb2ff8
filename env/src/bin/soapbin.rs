//! The soap-bin reference benchmark (`shared/scenes/soap-bin.md`): prints
//! [`tightpack_env::soapbin::figures_json`] (S, A, B, C, D with the
//! specification's key names) as JSON.
//!
//! `cargo run --release -p tightpack-env --bin soapbin [-- --quick]`

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    match tightpack_env::soapbin::figures_json(quick) {
        Ok(v) => println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default()),
        Err(e) => {
            eprintln!("soapbin: {e}");
            std::process::exit(1);
        }
    }
}
