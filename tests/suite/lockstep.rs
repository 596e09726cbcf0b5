//! Lockstep over a lossy link: a UDP relay between `fly --lockstep` and the SITL in lockstep
//! drops every 7th datagram each way (markers, replies, setpoints, telemetry alike). The
//! handshake must neither deadlock nor fall out of step: unanswered markers are resent, a
//! resent marker is answered again (both resends are copies, sequence number included),
//! and the hover holds. Plant time, SI, NED.

use crate::common::fly::{airborne, error_from, hover_options, start_sitl_with};
use slung::fly::run::{run, FlySettings};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;

/// The lockstep frames a relay saw: (from the server, sequence number, TIMESYNC tc1, ts1).
type Seen = Arc<std::sync::Mutex<Vec<(bool, u8, i64, i64)>>>;

/// Note the TIMESYNC frames of one datagram in `seen`.
fn note_timesync(seen: &Seen, from_server: bool, datagram: &[u8]) {
    use slung::link::frame::parse_frame;
    use slung::link::MavMessage;
    if let Ok(f) = parse_frame(datagram) {
        if let Ok(MavMessage::TIMESYNC(t)) = f.decode() {
            let s = (from_server, f.header.sequence, t.tc1, t.ts1);
            seen.lock().unwrap().push(s);
        }
    }
}

/// Relay datagrams between `client` (bound here; the peer learnt from its first datagram)
/// and the server at `server_port`, dropping every `nth` in each direction; counts drops
/// and notes every TIMESYNC frame before the drop in `seen`.
async fn lossy_relay(server_port: u16, nth: u64, dropped: Arc<AtomicU64>, seen: Seen) -> u16 {
    let front = Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
    let back = Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
    back.connect(("127.0.0.1", server_port)).await.unwrap();
    let port = front.local_addr().unwrap().port();
    let client = Arc::new(tokio::sync::Mutex::new(None));
    {
        let (front, back, client, dropped, seen) = (
            front.clone(),
            back.clone(),
            client.clone(),
            dropped.clone(),
            seen.clone(),
        );
        tokio::spawn(async move {
            let mut buf = vec![0u8; 2048];
            let mut n = 0u64;
            while let Ok((len, from)) = front.recv_from(&mut buf).await {
                *client.lock().await = Some(from);
                note_timesync(&seen, false, &buf[..len]);
                n += 1;
                if n.is_multiple_of(nth) {
                    dropped.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let _ = back.send(&buf[..len]).await;
            }
        });
    }
    tokio::spawn(async move {
        let mut buf = vec![0u8; 2048];
        let mut n = 0u64;
        while let Ok(len) = back.recv(&mut buf).await {
            note_timesync(&seen, true, &buf[..len]);
            n += 1;
            if n.is_multiple_of(nth) {
                dropped.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            if let Some(to) = *client.lock().await {
                let _ = front.send_to(&buf[..len], to).await;
            }
        }
    });
    port
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_survives_lost_datagrams_both_ways() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("lossy.tlog");
    let epoch = Instant::now();
    let sitl = start_sitl_with(airborne(), "udpin:127.0.0.1:0", epoch, true).await;
    let dropped = Arc::new(AtomicU64::new(0));
    let seen: Seen = Default::default();
    let relay = lossy_relay(sitl.port, 7, dropped.clone(), seen.clone()).await;
    let mut opts = hover_options(format!("udpout:127.0.0.1:{relay}"), &tlog);
    opts.lockstep = true;
    // Ctrl-C at 6 s of plant time.
    let mut snap = sitl.snap.clone();
    let shutdown = async move {
        while snap.borrow_and_update().t < 6.0 {
            if snap.changed().await.is_err() {
                std::future::pending::<()>().await;
            }
        }
    };
    let started = Instant::now();
    let report = tokio::time::timeout(
        Duration::from_secs(30),
        run(FlySettings::default(), opts, shutdown),
    )
    .await
    .expect("no deadlock: fly ends")
    .expect("fly runs");
    let wall = started.elapsed().as_secs_f64();
    let trace = sitl.stop().await;
    let lost = dropped.load(Ordering::Relaxed);
    eprintln!(
        "{lost} datagrams dropped; {:.1} s of wall time; phases {:?}; failsafe {:?}",
        wall, report.phases, report.failsafe
    );
    assert!(lost > 500, "the relay dropped {lost}");
    assert!(report.failsafe.is_none(), "{:?}", report.failsafe);
    // A resent marker, and a resent reply, is a copy of the first send (the relay may drop
    // either): the same sequence number as the
    // first send, so the receiver's loss count and its tlog do not depend on the wall clock.
    let seen = seen.lock().unwrap().clone();
    for (from_server, what) in [(true, "marker"), (false, "reply")] {
        let mut seq_of: std::collections::BTreeMap<(i64, i64), u8> = Default::default();
        let mut copies = 0;
        for &(fs, seq, tc1, ts1) in seen.iter().filter(|s| s.0 == from_server) {
            // The key: a marker by its plant time; a reply by the marker it answers.
            let key = if fs { (0, ts1) } else { (1, ts1) };
            assert_eq!(fs, tc1 == 0, "{what}: tc1 {tc1}");
            if let Some(first) = seq_of.insert(key, seq) {
                copies += 1;
                assert_eq!(first, seq, "{what} for {ts1} ns resent with another number");
            }
        }
        eprintln!("{what}: {} sent, {copies} copies", seq_of.len());
        assert!(copies > 20, "{what}: {copies} copies");
    }
    // Still lockstep: fly's ticks sit on the 80 Hz grid of plant time, every one of them
    // (a lost marker is resent, never skipped).
    let t: Vec<f64> = report.ticks.iter().map(|k| k.t).collect();
    assert!(t.len() > 300, "{} ticks", t.len());
    // Where not, which ticks (a lockstep clock that heard no marker for STALL_S of wall
    // time runs on the wall clock: a stalled process, not a lost datagram, does that).
    let off: Vec<(f64, f64)> = t
        .windows(2)
        .filter(|w| ((w[1] - w[0]) * 80.0 - 1.0).abs() >= 1e-3)
        .map(|w| (w[0], w[1] - w[0]))
        .take(8)
        .collect();
    assert!(
        off.is_empty(),
        "ticks off the 80 Hz grid (tick time, interval) [s]: {off:?}"
    );
    // The hover held (the start position, [0, 0, -1.5] m NED) over the flight.
    let truth: Vec<_> = trace
        .iter()
        .filter(|s| s.snap.t > 1.0 && s.snap.t < 6.0)
        .map(|s| s.snap)
        .collect();
    let (worst, mean) = error_from(&truth, [0.0, 0.0, -1.5]);
    assert!(
        worst < 0.05 && mean < 0.02,
        "worst {worst} m, mean {mean} m"
    );
}
