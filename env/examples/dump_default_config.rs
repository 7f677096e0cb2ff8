//! Print the default cell configuration as TOML (`cargo run --example dump_default_config`).
fn main() {
    print!("{}", tightpack_env::CellConfig::default().to_toml_string());
}
