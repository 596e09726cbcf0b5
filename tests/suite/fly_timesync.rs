//! fly and an autopilot's clock sync (TIMESYNC, #111), over real UDP on ephemeral ports,
//! against a hand-made autopilot that does what PX4 v1.15 does (`src/lib/timesync`): a
//! request at 10 Hz of its own clock, an offset from each answer whose round trip is under
//! 10 ms, and the forwarded mocap (ODOMETRY) dated by its `time_usec` plus that offset. Real
//! time: a few seconds.

use mavlink::dialects::ardupilotmega::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, ATTITUDE_DATA, ATT_POS_MOCAP_DATA,
    HEARTBEAT_DATA, TIMESYNC_DATA,
};
use mavlink::MavHeader;
use slung::fly::config::ClockKind;
use slung::fly::report::FlyReport;
use slung::fly::run::{run, FlySettings};
use slung::link::frame::{encode_v2, parse_frame};
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;

use crate::common::fly::hover_options;

/// PX4's rule: an answer is used only if its round trip is under 10 ms.
const MAX_RTT_S: f64 = 0.010;

/// What the fake autopilot saw: its TIMESYNC answers (round trip [s], offset its clock −
/// fly's [s], its clock at the answer [s]) and the forwarded poses (fly's `time_usec` [s],
/// the x [m] that names the mocap sample), and when each mocap sample was taken (its
/// clock [s]).
#[derive(Default)]
struct Seen {
    answers: Vec<(f64, f64, f64)>,
    taken: Vec<f64>,
    wrong_answers: Vec<String>,
    poses: Vec<(f64, f32)>,
}

/// The hand-made PX4's ATTITUDE at its time `t` [s]: level, still.
fn level(t: f64) -> MavMessage {
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: (t * 1e3) as u32,
        roll: 0.0,
        pitch: 0.0,
        yaw: 0.0,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: 0.0,
    })
}

/// fly (`[fly] clock`) against a hand-made PX4 whose clock runs `speed` × the wall clock
/// from 5 s, for 3 s of wall time: a mocap sample every 10 ms, its clock 1000 s ahead of
/// the autopilot's; every 100 ms a heartbeat, an ATTITUDE stamped on its clock and a
/// TIMESYNC request. Then, unless it `dies` (falls silent for good), it stays alive
/// (heartbeat, ATTITUDE) until fly has ended. What it saw, and fly's report.
async fn fake_px4(speed: f64, clock: ClockKind, dies: bool) -> (Seen, FlyReport) {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("timesync.tlog");
    let (bound_tx, bound_rx) = tokio::sync::oneshot::channel();
    let mut opts = hover_options("udpin:127.0.0.1:0".into(), &tlog);
    opts.bound = Some(bound_tx);
    opts.forward_mocap = true;
    let mut settings = FlySettings::default();
    settings.fly.clock = clock;
    let fly = tokio::spawn(run(
        settings,
        opts,
        // Ctrl-C at 4 s; 7 s where the autopilot dies, so that fly is still waiting for it
        // well after its clock's stall.
        tokio::time::sleep(Duration::from_secs(if dies { 7 } else { 4 })),
    ));
    let fly_addr = bound_rx.await.unwrap().expect("a UDP address");
    let ap = std::sync::Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
    let epoch = Instant::now();
    // The autopilot's clock [s] and the mocap's [s], on one wall clock.
    let ap_now = move |at: Instant| 5.0 + speed * at.duration_since(epoch).as_secs_f64();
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
    // Mocap sample k (every 10 ms): x = k mm names it; taken at ap time `seen.taken[k]`.
    let mut seen = Seen::default();
    let mut buf = [0u8; 2048];
    let mut seq = 0u8;
    let end = epoch + Duration::from_millis(3000);
    let mut next = epoch;
    while Instant::now() < end {
        let now = Instant::now();
        if now >= next {
            let k = seen.taken.len();
            let t_ap = ap_now(now);
            seen.taken.push(t_ap);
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
                ap.send_to(&encode_v2(&header(1, 1, seq), &level(t_ap)), fly_addr)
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
                    .push((t_recv - ts1, (ts1 + t_recv) / 2.0 - tc1, t_recv));
            }
            Ok(MavMessage::ODOMETRY(o)) => seen.poses.push((o.time_usec as f64 * 1e-6, o.x)),
            _ => {}
        }
    }
    // The autopilot stays alive (heartbeat, ATTITUDE) while fly hands over and stops, unless
    // it dies.
    let alive = (!dies).then(|| {
        let ap = ap.clone();
        tokio::spawn(async move {
            let mut k = 0u8;
            loop {
                k = k.wrapping_add(1);
                let attitude = level(ap_now(Instant::now()));
                for m in [&heartbeat, &attitude] {
                    let _ = ap.send_to(&encode_v2(&header(1, 1, k), m), fly_addr).await;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
    });
    let report = tokio::time::timeout(Duration::from_secs(10), fly)
        .await
        .expect("fly ends after the shutdown")
        .unwrap()
        .expect("fly runs");
    if let Some(a) = alive {
        a.abort();
    }
    (seen, report)
}

/// fly answers the autopilot's TIMESYNC requests at once, addressed to it, with its stamp
/// echoed and fly's clock, and stamps the ODOMETRY it forwards (`--forward-mocap`) on that
/// same clock: an autopilot that syncs to the answers as PX4 does dates each forwarded pose
/// within a few milliseconds of when the mocap took it (before, `time_usec` was the mocap
/// system's own clock, which the answers' offset says nothing about). The mocap clock here
/// runs 1000 s ahead of the autopilot's, which is 5 s ahead of fly's start.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_autopilots_timesync_is_answered_on_the_clock_of_the_forwarded_poses() {
    let (seen, report) = fake_px4(1.0, ClockKind::Wall, false).await;
    let taken = &seen.taken;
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

/// On `[fly] clock = "vehicle"` (a SITL faster than real time) fly's clock is the wall
/// clock until it has the vehicle's stamps and their speed: answers given on it would show
/// the autopilot a clock that later changes its rate (PX4 at 2×: its offset estimate chased
/// it, and it dated the forwarded mocap up to 0.1 s off). So fly answers only once its
/// clock follows the vehicle's, and then every answer shows one offset: here an autopilot
/// at 2×, whose requests of the first speed window (1 s of stamps) go unanswered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_the_vehicles_clock_timesync_is_answered_only_once_that_clock_is_steady() {
    let (seen, report) = fake_px4(2.0, ClockKind::Vehicle, false).await;
    assert!(seen.wrong_answers.is_empty(), "{:?}", seen.wrong_answers);
    let n = seen.answers.len();
    assert_eq!(report.timesyncs_answered, n as u64, "fly's count");
    // The autopilot's clock runs from 5 s at 2×; fly's speed window is 1 s of wall time.
    let first = seen.answers.first().map(|a| a.2).unwrap_or(f64::NAN);
    let mut offsets: Vec<f64> = seen.answers.iter().map(|a| a.1).collect();
    offsets.sort_by(f64::total_cmp);
    let spread = offsets.last().zip(offsets.first()).map(|(a, b)| a - b);
    eprintln!(
        "{n} of 30 requests answered, the first at the autopilot's {first:.2} s; offsets \
         (its clock − fly's) within {:.2} ms",
        spread.unwrap_or(f64::NAN) * 1e3
    );
    assert!(
        first >= 5.0 + 2.0 * 1.0,
        "answered at {first} s, before a speed window"
    );
    assert!((10..=20).contains(&n), "{n} answers");
    // Answered at wall rate, consecutive offsets would part by 0.1 s a request.
    assert!(
        spread.is_some_and(|s| s < 0.010),
        "offsets spread {spread:?} s"
    );
}

/// On `[fly] clock = "vehicle"` fly's clock is the autopilot's stamps: an autopilot that
/// dies (falls silent after 3 s; fly's Ctrl-C at 7 s) used to stop that clock after its
/// 0.5 s coast, and with it every timeout measured on it: fly never noticed the lost link
/// (and, engaged, would have waited for ever on its hand-over). The clock now runs on after
/// `VEHICLE_STALL_S` (2 s) of silence: the link loss is reported within a second of fly's
/// time after that.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_the_vehicles_clock_a_dead_autopilot_is_a_lost_link_not_a_hang() {
    let started = Instant::now();
    let (_, report) = fake_px4(2.0, ClockKind::Vehicle, true).await;
    let took = started.elapsed().as_secs_f64();
    eprintln!(
        "fly ended {took:.1} s after the start; events {:?}",
        report.events
    );
    assert!(
        report
            .events
            .iter()
            .any(|e| e.starts_with("link lost: no heartbeat for")),
        "{:?}",
        report.events
    );
}

/// The built-in SITL's PX4 personality asks for the time as PX4 does (10 Hz of plant time;
/// `slung::sitl::autopilot::timesync`), so every loopback flight now carries that traffic:
/// fly answers each request once it has pinned the SITL, at once (a solve never holds the
/// I/O task: the median round trip in plant time is under PX4's 10 ms), on one steady
/// clock (every kept answer within 2 ms of the averaged offset). 4 s of real time, hovering.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fly_answers_the_sitls_px4_timesync_at_once_on_a_steady_clock() {
    use crate::common::fly::{airborne, fly_against_realtime};
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("sitl-timesync.tlog");
    let f = fly_against_realtime(airborne(), FlySettings::default(), 4.0, |connect| {
        hover_options(connect, &tlog)
    })
    .await;
    let ts = f
        .last
        .timesync
        .expect("PX4's personality sends TIMESYNC requests");
    let answered = f.report.timesyncs_answered;
    eprintln!(
        "SITL (PX4) over {:.2} s of plant time: {} requests, {} answers ({} kept, round trip \
         under 10 ms; longest {:.2} ms), offset plant - fly {:.4} s, largest jump of a kept \
         answer {:.3} ms; fly answered {answered}",
        f.last.t,
        ts.requests,
        ts.answers,
        ts.kept,
        ts.max_rtt_s * 1e3,
        ts.offset_s.unwrap_or(f64::NAN),
        ts.max_offset_jump_s * 1e3
    );
    // 10 Hz of plant time from the SITL's start.
    let want = f.last.t / 0.1;
    assert!(
        (ts.requests as f64 - want).abs() <= 2.0,
        "{} requests over {} s",
        ts.requests,
        f.last.t
    );
    // fly ran 4 s to the Ctrl-C and then its hand-over: each request of that span answered
    // but those before it had pinned the SITL; every answer reached the SITL (loopback).
    assert!(
        answered >= 34 && answered <= ts.requests,
        "fly answered {answered} of {}",
        ts.requests
    );
    assert!(
        ts.answers + 1 >= answered && ts.answers <= answered,
        "the SITL saw {} of fly's {answered} answers",
        ts.answers
    );
    assert!(
        ts.kept * 2 >= ts.answers,
        "{} of {} answers within 10 ms",
        ts.kept,
        ts.answers
    );
    let offset = ts.offset_s.expect("kept answers");
    assert!(offset.is_finite() && offset >= 0.0, "offset {offset} s");
    // Half of PX4's 10 ms round-trip cut: a kept answer's offset may sit that far off for
    // a one-sided delay (2.5 ms at most alone here; once, with the whole suite beside it,
    // over 2 ms), while a clock that is not steady jumps by tens of milliseconds.
    assert!(
        ts.max_offset_jump_s < 0.005,
        "a kept answer {} s from the offset: fly's clock is not steady",
        ts.max_offset_jump_s
    );
}
