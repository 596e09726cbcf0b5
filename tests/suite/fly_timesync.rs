//! fly and an autopilot's clock sync (TIMESYNC, #111), over real UDP on ephemeral ports,
//! against a hand-made autopilot that does what PX4 v1.15 does (`src/lib/timesync`): a
//! request at 10 Hz of its own clock, an offset from each answer whose round trip is under
//! 10 ms, and the forwarded mocap (ODOMETRY) dated by its `time_usec` plus that offset. Real
//! time: a few seconds.

use mavlink::dialects::ardupilotmega::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, ATT_POS_MOCAP_DATA, HEARTBEAT_DATA,
    TIMESYNC_DATA,
};
use mavlink::MavHeader;
use slung::fly::run::{run, FlySettings};
use slung::link::frame::{encode_v2, parse_frame};
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;

use crate::common::fly::hover_options;

/// PX4's rule: an answer is used only if its round trip is under 10 ms.
const MAX_RTT_S: f64 = 0.010;

/// What the fake autopilot saw: its TIMESYNC answers (round trip [s], offset its clock −
/// fly's [s]) and the forwarded poses (fly's `time_usec` [s], the x [m] that names the mocap
/// sample).
#[derive(Default)]
struct Seen {
    answers: Vec<(f64, f64)>,
    wrong_answers: Vec<String>,
    poses: Vec<(f64, f32)>,
}

/// fly answers the autopilot's TIMESYNC requests at once, addressed to it, with its stamp
/// echoed and fly's clock, and stamps the ODOMETRY it forwards (`--forward-mocap`) on that
/// same clock: an autopilot that syncs to the answers as PX4 does dates each forwarded pose
/// within a few milliseconds of when the mocap took it (before, `time_usec` was the mocap
/// system's own clock, which the answers' offset says nothing about). The mocap clock here
/// runs 1000 s ahead of the autopilot's, which is 5 s ahead of fly's start.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_autopilots_timesync_is_answered_on_the_clock_of_the_forwarded_poses() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("timesync.tlog");
    let (bound_tx, bound_rx) = tokio::sync::oneshot::channel();
    let mut opts = hover_options("udpin:127.0.0.1:0".into(), &tlog);
    opts.bound = Some(bound_tx);
    opts.forward_mocap = true;
    let fly = tokio::spawn(run(
        FlySettings::default(),
        opts,
        tokio::time::sleep(Duration::from_secs(4)),
    ));
    let fly_addr = bound_rx.await.unwrap().expect("a UDP address");
    let ap = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let epoch = Instant::now();
    // The autopilot's clock [s] and the mocap's [s], on one wall clock.
    let ap_now = |at: Instant| 5.0 + at.duration_since(epoch).as_secs_f64();
    let mocap_offset = 1000.0;
    let header = |system_id, component_id, sequence| MavHeader {
        system_id,
        component_id,
        sequence,
    };
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    });
    // Mocap sample k (every 10 ms): x = k mm names it; taken at ap time `taken[k]`.
    let mut taken: Vec<f64> = Vec::new();
    let mut seen = Seen::default();
    let mut buf = [0u8; 2048];
    let mut seq = 0u8;
    let end = epoch + Duration::from_millis(3000);
    let mut next = epoch;
    while Instant::now() < end {
        let now = Instant::now();
        if now >= next {
            let k = taken.len();
            let t_ap = ap_now(now);
            taken.push(t_ap);
            let mocap = MavMessage::ATT_POS_MOCAP(ATT_POS_MOCAP_DATA {
                time_usec: ((t_ap + mocap_offset) * 1e6) as u64,
                q: [1.0, 0.0, 0.0, 0.0],
                x: k as f32 * 1e-3,
                y: 0.0,
                z: -1.5,
                covariance: [0.0; 21],
            });
            seq = seq.wrapping_add(1);
            ap.send_to(&encode_v2(&header(200, 1, seq), &mocap), fly_addr)
                .await
                .unwrap();
            if k.is_multiple_of(10) {
                ap.send_to(&encode_v2(&header(1, 1, seq), &heartbeat), fly_addr)
                    .await
                    .unwrap();
                let request = MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: 0,
                    ts1: (ap_now(Instant::now()) * 1e9) as i64,
                    target_system: 0,
                    target_component: 0,
                });
                ap.send_to(&encode_v2(&header(1, 1, seq), &request), fly_addr)
                    .await
                    .unwrap();
            }
            next += Duration::from_millis(10);
        }
        let wait = next.saturating_duration_since(Instant::now());
        let Ok(Ok((n, _))) = tokio::time::timeout(wait, ap.recv_from(&mut buf)).await else {
            continue;
        };
        let t_recv = ap_now(Instant::now());
        let Ok(f) = parse_frame(&buf[..n]) else {
            continue;
        };
        match f.decode() {
            Ok(MavMessage::TIMESYNC(ts)) => {
                if ts.tc1 <= 0 || (ts.target_system, ts.target_component) != (1, 1) {
                    seen.wrong_answers.push(format!("{ts:?}"));
                    continue;
                }
                // PX4's Timesync::update: round trip and offset (its clock − fly's).
                let ts1 = ts.ts1 as f64 * 1e-9;
                let tc1 = ts.tc1 as f64 * 1e-9;
                seen.answers
                    .push((t_recv - ts1, (ts1 + t_recv) / 2.0 - tc1));
            }
            Ok(MavMessage::ODOMETRY(o)) => seen.poses.push((o.time_usec as f64 * 1e-6, o.x)),
            _ => {}
        }
    }
    let report = tokio::time::timeout(Duration::from_secs(10), fly)
        .await
        .expect("fly ends after the shutdown")
        .unwrap()
        .expect("fly runs");
    assert!(seen.wrong_answers.is_empty(), "{:?}", seen.wrong_answers);
    // 30 requests over 3 s; the first come before fly has pinned the autopilot (its first
    // heartbeat rides with them), and are not answered.
    let n = seen.answers.len();
    assert!((25..=30).contains(&n), "{n} answers to 30 requests");
    assert_eq!(report.timesyncs_answered, n as u64, "fly's count");
    let mut rtt: Vec<f64> = seen.answers.iter().map(|a| a.0).collect();
    rtt.sort_by(f64::total_cmp);
    let fast: Vec<f64> = seen
        .answers
        .iter()
        .filter(|a| a.0 < MAX_RTT_S)
        .map(|a| a.1)
        .collect();
    let offset = fast.iter().sum::<f64>() / fast.len().max(1) as f64;
    // The dating error of each forwarded pose, as such an autopilot dates it.
    let mut err: Vec<f64> = seen
        .poses
        .iter()
        .filter_map(|&(t_fly, x)| {
            let k = (f64::from(x) * 1e3).round() as usize;
            Some(t_fly + offset - taken.get(k)?)
        })
        .collect();
    err.sort_by(f64::total_cmp);
    eprintln!(
        "{n} answers: round trip median {:.2} ms, max {:.2} ms ({} under 10 ms), offset {offset:.4} s; \
         {} poses forwarded, dated {:+.2} .. {:+.2} ms (median {:+.2} ms) from when they were taken",
        rtt[n / 2] * 1e3,
        rtt[n - 1] * 1e3,
        fast.len(),
        err.len(),
        err[0] * 1e3,
        err[err.len() - 1] * 1e3,
        err[err.len() / 2] * 1e3
    );
    assert!(rtt[n / 2] < MAX_RTT_S, "median round trip {} s", rtt[n / 2]);
    assert!(fast.len() >= n / 2, "{} of {n} answers usable", fast.len());
    assert!(err.len() > 200, "{} poses forwarded", err.len());
    // fly's clock maps the mocap's by the smallest latency seen: each pose dated within
    // that latency's jitter of when it was taken, not 1000 s off.
    assert!(
        err[err.len() / 2].abs() < 0.005 && err[0] > -0.02 && err[err.len() - 1] < 0.02,
        "dating errors {:?} .. {:?} s",
        err[0],
        err[err.len() - 1]
    );
}
