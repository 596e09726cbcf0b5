//! The `slung` command line; everything it does lives in the library (`slung::cli`).
fn main() -> anyhow::Result<()> {
    slung::cli::main()?;
    Ok(())
}
