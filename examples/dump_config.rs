//! Print `Config::default()` as TOML (used to refresh config/default.toml's later sections).
fn main() {
    print!(
        "{}",
        toml::to_string(&slung::config::Config::default()).unwrap()
    );
}
