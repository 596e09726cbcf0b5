//! Writes the damaged copies of a tlog that tests/suite/replay_damaged.rs replays (the same
//! seeded damage), so that `slung replay` can be timed on them from the command line:
//!
//! ```sh
//! cargo run --release --example damaged_tlogs -- tests/data/flight.tlog /tmp/damaged
//! for f in /tmp/damaged/*.tlog; do /usr/bin/time -f "%e s $f" target/release/slung replay "$f" --json >/dev/null; done
//! ```

#[path = "../tests/common/damage.rs"]
mod damage;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: damaged_tlogs SOURCE.tlog OUT_DIR");
        std::process::exit(2);
    }
    let src = std::fs::read(&args[1]).unwrap_or_else(|e| {
        eprintln!("{}: {e}", args[1]);
        std::process::exit(1)
    });
    let dir = std::path::Path::new(&args[2]);
    std::fs::create_dir_all(dir).expect("create the output folder");
    let other = damage::as_other_gcs(&src);
    for (label, base) in [("fly", &src), ("other-gcs", &other)] {
        let mut copies = vec![(format!("{label}-clean"), base.clone())];
        for seed in [1u64, 2, 3] {
            copies.push((
                format!("{label}-stamps-{seed}"),
                damage::stamps(base, seed, 4).0,
            ));
        }
        for seed in [11u64, 12] {
            copies.push((
                format!("{label}-bytes-{seed}"),
                damage::bytes(base, seed, 300, 12).0,
            ));
            copies.push((
                format!("{label}-everything-{seed}"),
                damage::everything(base, seed).0,
            ));
        }
        for (name, bytes) in copies {
            let path = dir.join(format!("{name}.tlog"));
            std::fs::write(&path, bytes).expect("write a copy");
            println!("{}", path.display());
        }
    }
}
