//! Issue 8, the must-show tests, over real UDP on ephemeral ports: MAVLink 2 signing
//! (another process, pymavlink, is ignored unsigned or wrongly signed and obeyed when
//! signed; replays and stale timestamps are refused and counted), `slung fly`'s sender
//! allow-lists (a rogue mocap sender from another address, wrong system and component
//! ids), a signed flight with unsigned injection on both sides, the command line's signing
//! errors, and the soak: 10⁵ hostile datagrams of every kind to each process while fly
//! flies the SITL.
//!
//! The fly tests put a UDP proxy between fly and the SITL: it forwards both ways, and
//! frames injected from its socket arrive from the address each side has pinned (an
//! insider on the path), while a second socket is an outsider at another address.

use crate::common;

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::MavHeader;
use slung::cli::build_controller;
use slung::config::Config;
use slung::fly::run::{run, FlyOptions, FlyReport, FlySettings};
use slung::fly::Phase;
use slung::link::conn::Link;
use slung::link::frame::encode_v2;
use slung::link::signing::{Signer, SigningConfig, SigningKey, UnsignedPolicy};
use slung::mpc::{ControllerKind, Hover, Reference};
use slung::sitl::server::{Server, ServerOptions};
use slung::sitl::{FlightMode, SitlConfig, Snapshot};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;
use tokio::sync::{mpsc, oneshot, watch};

const KEY: [u8; 32] = [0x5a; 32];

/// The soak takes this exclusively and the other real-time tests of this module shared, so
/// that the soak's setpoint-rate bound is not measured while they load the two cores (the
/// firmware flights of the `system` binary fly beside it: child processes that leave most
/// of the CPU idle).
static REAL_TIME: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());
const WRONG_KEY: [u8; 32] = [0xa5; 32];

fn signing(key: [u8; 32], link_id: u8) -> SigningConfig {
    SigningConfig {
        key: SigningKey(key),
        link_id,
        unsigned: UnsignedPolicy::Reject,
    }
}

fn hex(k: &[u8; 32]) -> String {
    k.iter().map(|b| format!("{b:02x}")).collect()
}

fn header(sysid: u8, compid: u8) -> MavHeader {
    MavHeader {
        system_id: sysid as u32,
        component_id: compid,
        sequence: 0,
    }
}

/// A rate setpoint (type_mask 128 = ATTITUDE_IGNORE) to system 1 component 1.
fn setpoint(yaw_rate: f32, thrust: f32) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(apm::SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        q: [1.0, 0.0, 0.0, 0.0],
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: yaw_rate,
        thrust,
        target_system: 1,
        target_component: 1,
        type_mask: apm::AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
        thrust_body: [0.0; 3],
    })
}

fn mocap(time_usec: u64, p: [f32; 3]) -> MavMessage {
    MavMessage::ATT_POS_MOCAP(apm::ATT_POS_MOCAP_DATA {
        time_usec,
        q: [1.0, 0.0, 0.0, 0.0],
        x: p[0],
        y: p[1],
        z: p[2],
        covariance: [f32::NAN; 21],
    })
}

fn attitude(roll: f32) -> MavMessage {
    MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        time_boot_ms: 1000,
        roll,
        pitch: 0.0,
        yaw: 0.0,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: 0.0,
    })
}

fn unix_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64
}

fn airborne() -> SitlConfig {
    SitlConfig {
        start_airborne: true,
        ..SitlConfig::default()
    }
}

// ---------------------------------------------------------------------------------------
// Rig: SITL on udpin, a forwarding proxy, fly on udpout to the proxy.

struct Rig {
    proxy: Arc<UdpSocket>,
    proxy_addr: SocketAddr,
    fly_addr: watch::Receiver<Option<SocketAddr>>,
    sitl_addr: SocketAddr,
    sitl_link: Arc<Link>,
    trace: mpsc::UnboundedReceiver<Snapshot>,
    stop: oneshot::Sender<()>,
    sitl_task: tokio::task::JoinHandle<Result<slung::sitl::Sim, slung::sitl::server::SitlError>>,
    proxy_task: tokio::task::JoinHandle<()>,
}

async fn rig(sitl: SitlConfig, sitl_signing: Option<SigningConfig>) -> Rig {
    let (trace_tx, trace) = mpsc::unbounded_channel();
    let mut opts = ServerOptions {
        link: "udpin:127.0.0.1:0".into(),
        trace: Some(trace_tx),
        ..ServerOptions::default()
    };
    opts.link_options.signing = sitl_signing;
    let server = Server::bind(sitl, opts).await.unwrap();
    let sitl_addr = server.local_addr().unwrap();
    let sitl_link = server.link();
    let (stop, stop_rx) = oneshot::channel::<()>();
    let sitl_task = tokio::spawn(server.run(async {
        let _ = stop_rx.await;
    }));
    let proxy = Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
    let proxy_addr = proxy.local_addr().unwrap();
    let (fly_tx, fly_addr) = watch::channel(None::<SocketAddr>);
    let p = proxy.clone();
    let proxy_task = tokio::spawn(async move {
        let mut buf = vec![0u8; 65_536];
        loop {
            let Ok((n, from)) = p.recv_from(&mut buf).await else {
                continue;
            };
            if from == sitl_addr {
                let to = *fly_tx.borrow();
                if let Some(f) = to {
                    let _ = p.send_to(&buf[..n], f).await;
                }
            } else {
                if fly_tx.borrow().is_none() {
                    fly_tx.send_replace(Some(from));
                }
                if *fly_tx.borrow() == Some(from) {
                    let _ = p.send_to(&buf[..n], sitl_addr).await;
                }
            }
        }
    });
    Rig {
        proxy,
        proxy_addr,
        fly_addr,
        sitl_addr,
        sitl_link,
        trace,
        stop,
        sitl_task,
        proxy_task,
    }
}

impl Rig {
    async fn fly_address(&self) -> SocketAddr {
        let mut rx = self.fly_addr.clone();
        let a = rx.wait_for(|a| a.is_some()).await.unwrap();
        a.unwrap()
    }

    /// Stop the SITL; its snapshots (about one per ms) in order.
    async fn finish(mut self) -> Vec<Snapshot> {
        tokio::time::sleep(Duration::from_millis(200)).await;
        let _ = self.stop.send(());
        let _ = self.sitl_task.await;
        self.proxy_task.abort();
        let mut out = Vec::new();
        while let Ok(s) = self.trace.try_recv() {
            out.push(s);
        }
        out
    }
}

async fn fly_through(
    rig: &Rig,
    kind: ControllerKind,
    trajectory: Box<dyn Reference>,
    stop_after_s: f64,
    fly_signing: Option<SigningConfig>,
) -> FlyReport {
    let cfg = Config::default();
    let mut settings = FlySettings::default();
    settings.fly.settle_s = 0.0;
    let opts = FlyOptions {
        connect: format!("udpout:{}", rig.proxy_addr),
        mocap: None,
        arm: false,
        duration_s: 120.0,
        record: None,
        forward_mocap: false,
        status_line: false,
        controller: build_controller(&cfg, kind, "riccati").unwrap(),
        lqr: build_controller(&cfg, ControllerKind::Lqr, "riccati").unwrap(),
        trajectory,
        bound: None,
        signing: fly_signing,
        lockstep: false,
        realtime: false,
        stop_forwarding: None,
    };
    tokio::time::timeout(
        Duration::from_secs_f64(stop_after_s + 15.0),
        run(
            settings,
            opts,
            tokio::time::sleep(Duration::from_secs_f64(stop_after_s)),
        ),
    )
    .await
    .expect("fly ends after the shutdown")
    .expect("fly runs")
}

/// Largest |estimated vehicle position − reference| over the tracking ticks after `t_from`.
fn worst_tracking(r: &FlyReport, t_from: f64) -> f64 {
    r.ticks
        .iter()
        .zip(&r.tick_phases)
        .filter(|(t, p)| **p == Phase::Track && t.t >= t_from)
        .map(|(t, _)| (t.x.fixed_rows::<3>(0) - t.x_ref.fixed_rows::<3>(0)).norm())
        .fold(0.0, f64::max)
}

fn phases(r: &FlyReport) -> Vec<Phase> {
    r.phases.iter().map(|p| p.1).collect()
}

// ---------------------------------------------------------------------------------------
// (a) Another process: pymavlink, unsigned / wrong key / right key.

#[test]
fn pymavlink_unsigned_or_wrongly_signed_setpoints_are_ignored_and_signed_ones_obeyed() {
    let Some(py) = common::python_with("import pymavlink", "pymavlink") else {
        return;
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let _shared = REAL_TIME.read().await;
        let (trace_tx, mut trace) = mpsc::unbounded_channel();
        let mut opts = ServerOptions {
            link: "udpin:127.0.0.1:0".into(),
            trace: Some(trace_tx),
            ..ServerOptions::default()
        };
        opts.link_options.signing = Some(signing(KEY, 0));
        let server = Server::bind(airborne(), opts).await.unwrap();
        let port = server.local_addr().unwrap().port();
        let link = server.link();
        let (stop, stop_rx) = oneshot::channel::<()>();
        let task = tokio::spawn(server.run(async {
            let _ = stop_rx.await;
        }));
        let out = tokio::task::spawn_blocking(move || {
            std::process::Command::new(&py)
                .arg(common::repo().join("scripts/signing_peer.py"))
                .args([port.to_string(), hex(&KEY), hex(&WRONG_KEY), "2".into()])
                .output()
                .unwrap()
        })
        .await
        .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).to_string();
        assert!(
            out.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
        let _ = stop.send(());
        let _ = task.await;
        let mut snaps = Vec::new();
        while let Ok(s) = trace.try_recv() {
            snaps.push(s);
        }
        let s = link.stats();
        let c = snaps.last().unwrap().counters;
        eprintln!("{stdout}link {s:?}\nautopilot {c:?}");
        // 75 setpoints and one OFFBOARD request per phase.
        assert!(stdout.contains("SENT unsigned 76"), "{stdout}");
        assert_eq!(s.unsigned_rejected, 76, "every unsigned frame refused");
        assert_eq!(s.bad_signature, 76, "every wrongly signed frame refused");
        assert_eq!(s.replayed, 10, "the 10 replays refused");
        // Only phase C reached the autopilot: 75 setpoints outside offboard, then 50 obeyed.
        assert_eq!(c.setpoints_outside_offboard, 75, "{c:?}");
        assert_eq!(c.setpoints_obeyed, 50, "{c:?}");
        assert_eq!(
            c.rejected_sender + c.rejected_target + c.rejected_setpoint,
            0
        );
        // The unsigned and wrong-key OFFBOARD requests were not obeyed: offboard was entered
        // once, after the signed stream, and then the vehicle flew the signed setpoint:
        // yaw rate 0.2 rad/s, thrust 0.7918 × 14 N.
        let first_off = snaps
            .iter()
            .position(|s| s.mode == FlightMode::Offboard)
            .expect("offboard entered");
        assert!(snaps[first_off].counters.setpoints_outside_offboard == 75);
        let flown: Vec<&Snapshot> = snaps[first_off..]
            .iter()
            .filter(|s| s.mode == FlightMode::Offboard)
            .collect();
        assert!(flown.len() > 500, "{} ms in offboard", flown.len());
        for s in &flown {
            assert!((s.cmd[2] - 0.2).abs() < 1e-6, "yaw rate {}", s.cmd[2]);
            assert!(
                (s.cmd[3] - 0.7918 * 14.0).abs() < 1e-3,
                "thrust {}",
                s.cmd[3]
            );
        }
        // pymavlink verified the SITL's signed COMMAND_ACK of the signed request:
        // DO_SET_MODE (176) accepted (0). (It drops frames whose signature fails.)
        assert!(stdout.contains("ACK 176 0"), "{stdout}");
        assert_eq!(
            stdout.matches("ACK 176").count(),
            1,
            "only the signed request was answered"
        );
    });
}

// ---------------------------------------------------------------------------------------
// (c) Replays and stale timestamps, over a real socket.

/// Re-sign `frame` (a signed MAVLink 2 frame) with another link id and timestamp.
fn resign(frame: &[u8], key: &[u8; 32], link_id: u8, ts: u64) -> Vec<u8> {
    let mut out = frame.to_vec();
    let n = out.len();
    out[n - 13] = link_id;
    out[n - 12..n - 6].copy_from_slice(&ts.to_le_bytes()[..6]);
    let mut raw = [0u8; mavlink::consts::MAX_FRAME_SIZE];
    raw[..n].copy_from_slice(&out);
    let msg = mavlink::MAVLinkV2MessageRaw::from_bytes_unparsed(raw);
    let mut sig = [0u8; 6];
    msg.calculate_signature(key, &mut sig);
    out[n - 6..].copy_from_slice(&sig);
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replayed_or_stale_signed_frame_is_refused_and_counted() {
    let _shared = REAL_TIME.read().await;
    let (trace_tx, mut trace) = mpsc::unbounded_channel();
    let mut opts = ServerOptions {
        link: "udpin:127.0.0.1:0".into(),
        trace: Some(trace_tx),
        ..ServerOptions::default()
    };
    opts.link_options.signing = Some(signing(KEY, 0));
    let server = Server::bind(airborne(), opts).await.unwrap();
    let addr = server.local_addr().unwrap();
    let link = server.link();
    let (stop, stop_rx) = oneshot::channel::<()>();
    let task = tokio::spawn(server.run(async {
        let _ = stop_rx.await;
    }));
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut signer = Signer::new(signing(KEY, 3));
    let frames: Vec<Vec<u8>> = (0..3)
        .map(|_| {
            signer
                .sign(&encode_v2(&header(255, 190), &setpoint(0.0, 0.79)))
                .unwrap()
        })
        .collect();
    let ts = |f: &[u8]| {
        let mut b = [0u8; 8];
        b[..6].copy_from_slice(&f[f.len() - 12..f.len() - 6]);
        u64::from_le_bytes(b)
    };
    assert!(ts(&frames[0]) < ts(&frames[1]) && ts(&frames[1]) < ts(&frames[2]));
    let pause = || tokio::time::sleep(Duration::from_millis(5));
    // f0, f1 accepted; f1 again ×5: same timestamp, refused; f0: older, refused; f2 ok.
    for f in [&frames[0], &frames[1]] {
        sock.send_to(f, addr).await.unwrap();
        pause().await;
    }
    for _ in 0..5 {
        sock.send_to(&frames[1], addr).await.unwrap();
        pause().await;
    }
    sock.send_to(&frames[0], addr).await.unwrap();
    pause().await;
    sock.send_to(&frames[2], addr).await.unwrap();
    pause().await;
    // A new stream (link id 9) whose first timestamp is 2 minutes old: refused (the spec
    // allows a new stream at most one minute behind). The same frame stamped now: accepted.
    let now = slung::link::signing::signing_timestamp_now();
    let stale = resign(&frames[2], &KEY, 9, now - 2 * 60 * 100_000);
    sock.send_to(&stale, addr).await.unwrap();
    pause().await;
    let fresh = resign(&frames[2], &KEY, 9, now);
    sock.send_to(&fresh, addr).await.unwrap();
    // The same bytes signed with the wrong key: a bad signature, not a replay.
    let forged = resign(&frames[2], &WRONG_KEY, 9, now + 1);
    sock.send_to(&forged, addr).await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let _ = stop.send(());
    let _ = task.await;
    let mut last = None;
    while let Ok(s) = trace.try_recv() {
        last = Some(s);
    }
    let c = last.unwrap().counters;
    let s = link.stats();
    eprintln!("link {s:?}\nautopilot {c:?}");
    assert_eq!(s.replayed, 7, "5 repeats, 1 older, 1 stale new stream");
    assert_eq!(s.bad_signature, 1);
    assert_eq!(s.rx_ok, 4, "f0, f1, f2 and the fresh new stream");
    assert_eq!(
        c.setpoints_outside_offboard, 4,
        "the autopilot saw the four accepted setpoints only"
    );
}

// ---------------------------------------------------------------------------------------
// (b) fly's allow-lists: rogue mocap from another address, wrong ids from the pinned one.

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fly_ignores_a_rogue_mocap_sender_and_foreign_ids() {
    let _shared = REAL_TIME.read().await;
    let rig = rig(airborne(), None).await;
    let rogue = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let proxy = rig.proxy.clone();
    let fly_addr_rx = rig.fly_address();
    // Injection: from 2.5 s for 3 s at 100 Hz, each pose 1 m north of the hover point.
    let inject = async {
        let fly_addr = fly_addr_rx.await;
        tokio::time::sleep(Duration::from_millis(2500)).await;
        let mut n = [0u64; 4];
        let mut tick = tokio::time::interval(Duration::from_millis(10));
        let p = [1.0f32, 0.0, -1.5];
        for _ in 0..300 {
            tick.tick().await;
            let us = unix_us();
            // Pinned address, another system id: a second mocap system.
            let f = encode_v2(&header(201, 1), &mocap(us, p));
            proxy.send_to(&f, fly_addr).await.unwrap();
            // Pinned address, the mocap system id but an unknown body (component 7).
            let f = encode_v2(&header(200, 7), &mocap(us, p));
            proxy.send_to(&f, fly_addr).await.unwrap();
            n[0] += 2;
            // Pinned address, vehicle state from system 7 (not the autopilot): rolled 0.5.
            let f = encode_v2(&header(7, 1), &attitude(0.5));
            proxy.send_to(&f, fly_addr).await.unwrap();
            n[1] += 1;
            // Another address: the configured mocap ids (200/1), and the autopilot's (1/1).
            let f = encode_v2(&header(200, 1), &mocap(us, p));
            rogue.send_to(&f, fly_addr).await.unwrap();
            let f = encode_v2(&header(1, 1), &attitude(0.5));
            rogue.send_to(&f, fly_addr).await.unwrap();
            n[2] += 2;
        }
        n
    };
    let (report, sent) = tokio::join!(
        fly_through(
            &rig,
            ControllerKind::Lqr,
            Box::new(Hover::default()),
            7.0,
            None
        ),
        inject
    );
    let snaps = rig.finish().await;
    let r = &report;
    let last = snaps.last().unwrap();
    let truth = (last.state.r - Hover::default().position(0.0)).norm();
    let worst = worst_tracking(r, 2.5);
    eprintln!(
        "sent {sent:?}\nrejected {:?}\nphases {:?}\nworst estimated tracking error {worst:.4} m, true error at the end {truth:.4} m",
        r.rejected, r.phases
    );
    assert_eq!(r.rejected.mocap_sender, sent[0], "wrong mocap ids");
    assert_eq!(r.rejected.vehicle_sender, sent[1], "wrong vehicle id");
    assert_eq!(r.rejected.unpinned, sent[2], "another address");
    assert_eq!(r.link.from_unpinned, sent[2]);
    assert_eq!(r.rejected.invalid_fields + r.rejected.implausible_time, 0);
    assert!(phases(r).contains(&Phase::Track), "{:?}", r.phases);
    assert!(r.failsafe.is_none(), "{:?}", r.failsafe);
    // A single accepted rogue pose would pull the estimate ~1 m north (or be gated and
    // noticed); hovering, the LQR holds within centimetres.
    assert!(worst < 0.05, "estimated tracking error {worst} m");
    assert!(truth < 0.05, "true position error at the end {truth} m");
    assert!(r.session.contains("HandedOver(Hold)"), "{}", r.session);
}

// ---------------------------------------------------------------------------------------
// A signed flight: fly and the SITL sign; unsigned and wrongly signed injection from the
// pinned address is refused on both sides.

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signed_flight_refuses_unsigned_and_forged_frames_on_both_sides() {
    let _shared = REAL_TIME.read().await;
    let rig = rig(airborne(), Some(signing(KEY, 0))).await;
    let proxy = rig.proxy.clone();
    let sitl_addr = rig.sitl_addr;
    let fly_addr_rx = rig.fly_address();
    let inject = async {
        let fly_addr = fly_addr_rx.await;
        tokio::time::sleep(Duration::from_millis(2500)).await;
        let mut forger = Signer::new(signing(WRONG_KEY, 1));
        let mut n = [0u64; 4];
        let mut tick = tokio::time::interval(Duration::from_millis(10));
        // A heartbeat claiming the pilot switched to POSCTL: fly would end offboard control.
        let hb =
            slung::link::messages::autopilot_heartbeat(&slung::link::messages::AutopilotStatus {
                autopilot: slung::link::messages::AutopilotKind::Px4,
                vehicle_type: apm::MavType::MAV_TYPE_QUADROTOR,
                armed: true,
                custom_mode: 3 << 16,
                system_status: apm::MavState::MAV_STATE_ACTIVE,
            });
        // DO_SET_MODE AUTO.LAND to the SITL.
        let land = MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
            param1: 1.0,
            param2: 4.0,
            param3: 6.0,
            command: apm::MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 1,
            target_component: 1,
            ..apm::COMMAND_LONG_DATA::DEFAULT
        });
        for _ in 0..300 {
            tick.tick().await;
            let to_fly = [
                encode_v2(&header(1, 1), &hb),
                encode_v2(&header(200, 1), &mocap(unix_us(), [1.0, 0.0, -1.5])),
            ];
            for f in &to_fly {
                proxy.send_to(f, fly_addr).await.unwrap();
                proxy
                    .send_to(&forger.sign(f).unwrap(), fly_addr)
                    .await
                    .unwrap();
            }
            n[0] += 2;
            n[1] += 2;
            let to_sitl = [
                encode_v2(&header(255, 190), &setpoint(1.0, 0.2)),
                encode_v2(&header(255, 190), &land),
            ];
            for f in &to_sitl {
                proxy.send_to(f, sitl_addr).await.unwrap();
                proxy
                    .send_to(&forger.sign(f).unwrap(), sitl_addr)
                    .await
                    .unwrap();
            }
            n[2] += 2;
            n[3] += 2;
        }
        n
    };
    let (report, sent) = tokio::join!(
        fly_through(
            &rig,
            ControllerKind::Lqr,
            Box::new(Hover::default()),
            7.0,
            Some(signing(KEY, 1))
        ),
        inject
    );
    let sitl_stats = rig.sitl_link.stats();
    let snaps = rig.finish().await;
    let r = &report;
    let last = snaps.last().unwrap();
    eprintln!(
        "sent {sent:?}\nfly rejected {:?}\nsitl link {sitl_stats:?}\nphases {:?}\nevents {:#?}",
        r.rejected, r.phases, r.events
    );
    assert_eq!(r.rejected.unsigned, sent[0], "unsigned to fly");
    assert_eq!(r.rejected.bad_signature, sent[1], "forged to fly");
    assert_eq!(
        sitl_stats.unsigned_rejected, sent[2],
        "unsigned to the SITL"
    );
    assert_eq!(sitl_stats.bad_signature, sent[3], "forged to the SITL");
    assert_eq!(r.rejected.replayed + sitl_stats.replayed, 0);
    assert!(phases(r).contains(&Phase::Track), "{:?}", r.phases);
    assert!(r.failsafe.is_none(), "{:?}", r.failsafe);
    assert!(
        r.session.contains("HandedOver(Hold)"),
        "the fake POSCTL heartbeats did not end the session: {}",
        r.session
    );
    assert_eq!(
        last.mode,
        FlightMode::Hold,
        "no AUTO.LAND from the injection"
    );
    let truth = (last.state.r - Hover::default().position(0.0)).norm();
    assert!(truth < 0.05, "true position error at the end {truth} m");
    assert!(
        r.link.rx_ok > 1000,
        "fly heard the signed vehicle: {:?}",
        r.link
    );
}

// ---------------------------------------------------------------------------------------
// The command line: bad keys are named by their source.

fn slung_cmd(args: &[&str], env_key: Option<&str>) -> std::process::Output {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_slung"));
    c.args(args).env_remove("SLUNG_SIGNING_KEY");
    if let Some(k) = env_key {
        c.env("SLUNG_SIGNING_KEY", k);
    }
    c.output().expect("run slung")
}

fn stderr_of(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn bad_signing_keys_are_named_by_their_source() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.key");
    let o = slung_cmd(
        &["sitl", "--signing-key-file", missing.to_str().unwrap()],
        None,
    );
    assert!(!o.status.success());
    let e = stderr_of(&o);
    assert!(
        e.contains(&format!(
            "cannot read signing key file {}",
            missing.display()
        )),
        "{e}"
    );
    let short = dir.path().join("short.key");
    std::fs::write(&short, "ab".repeat(31) + "a\n").unwrap();
    let o = slung_cmd(
        &["fly", "--signing-key-file", short.to_str().unwrap()],
        None,
    );
    assert!(!o.status.success());
    let e = stderr_of(&o);
    assert!(
        e.contains(&format!("signing key file {}", short.display()))
            && e.contains("must be 64 hex digits (32 bytes); got 63 characters"),
        "{e}"
    );
    let o = slung_cmd(&["sitl"], Some(&("g".to_string() + &"0".repeat(63))));
    assert!(!o.status.success());
    let e = stderr_of(&o);
    assert!(
        e.contains("environment variable SLUNG_SIGNING_KEY")
            && e.contains("character 1 is not a hex digit"),
        "{e}"
    );
    assert!(!e.contains("g000"), "the key is not echoed: {e}");
    // Precedence: the key file over the environment (a bad variable is then never read),
    // the environment over `[signing] key_file`.
    let good = dir.path().join("good.key");
    std::fs::write(&good, hex(&KEY)).unwrap();
    let o = slung_cmd(
        &[
            "sitl",
            "--signing-key-file",
            good.to_str().unwrap(),
            "--connect",
            "udpout:nowhere",
        ],
        Some("not a key"),
    );
    let e = stderr_of(&o);
    assert!(
        e.contains("bad link address") && !e.contains("SLUNG_SIGNING_KEY"),
        "{e}"
    );
    let toml = dir.path().join("signing.toml");
    std::fs::write(
        &toml,
        format!("[signing]\nkey_file = \"{}\"\n", missing.display()),
    )
    .unwrap();
    let o = slung_cmd(&["sitl", "--config", toml.to_str().unwrap()], None);
    assert!(
        stderr_of(&o).contains(&format!(
            "cannot read signing key file {}",
            missing.display()
        )),
        "{}",
        stderr_of(&o)
    );
    let o = slung_cmd(
        &[
            "sitl",
            "--config",
            toml.to_str().unwrap(),
            "--connect",
            "udpout:nowhere",
        ],
        Some(&hex(&KEY)),
    );
    let e = stderr_of(&o);
    assert!(
        e.contains("bad link address") && !e.contains("missing.key"),
        "{e}"
    );
    let o = slung_cmd(&["fly", "--accept-unsigned"], None);
    assert!(!o.status.success());
    assert!(
        stderr_of(&o).contains("--accept-unsigned needs a signing key"),
        "{}",
        stderr_of(&o)
    );
    let o = slung_cmd(&["sitl", "--gcs-sysid", "0"], None);
    assert!(!o.status.success());
    assert!(
        stderr_of(&o).contains("sitl.autopilot.gcs_sysids"),
        "{}",
        stderr_of(&o)
    );
}

#[cfg(unix)]
#[test]
fn a_key_file_readable_by_others_is_warned_about() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("k");
    std::fs::write(&key, hex(&KEY)).unwrap();
    // A bad link address makes sitl exit right after reading the key.
    let args = [
        "sitl",
        "--signing-key-file",
        key.to_str().unwrap(),
        "--connect",
        "udpout:nowhere",
    ];
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = stderr_of(&slung_cmd(&args, None));
    assert!(
        e.contains("readable or writable by group or others (mode 644)") && e.contains("chmod 600"),
        "{e}"
    );
    assert!(
        e.contains("bad link address"),
        "then the address error: {e}"
    );
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    let e = stderr_of(&slung_cmd(&args, None));
    assert!(!e.contains("chmod 600"), "{e}");
    assert!(e.contains("bad link address"), "{e}");
}

// ---------------------------------------------------------------------------------------
// Soak: 10⁵ hostile datagrams to each process while fly flies the SITL.

/// Warnings of this process, captured (the rejection log lines of fly and the SITL).
static LOG: std::sync::Mutex<String> = std::sync::Mutex::new(String::new());

#[derive(Clone, Copy)]
struct Capture;

impl std::io::Write for Capture {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        LOG.lock()
            .unwrap_or_else(|p| p.into_inner())
            .push_str(&String::from_utf8_lossy(b));
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for Capture {
    type Writer = Capture;
    fn make_writer(&'a self) -> Capture {
        Capture
    }
}

/// Rejection log lines (`fly: rejected …` / `sitl: rejected …`) in `log`, counted by
/// (process, reason).
fn rejection_lines(log: &str) -> std::collections::BTreeMap<(String, String), u64> {
    let mut out = std::collections::BTreeMap::new();
    for line in log.lines() {
        for who in ["fly", "sitl"] {
            let Some(i) = line.find(&format!("{who}: rejected ")) else {
                continue;
            };
            let rest = &line[i..];
            let Some(j) = rest
                .find(": ")
                .and_then(|a| rest[a + 2..].find(": ").map(|b| a + 2 + b + 2))
            else {
                continue;
            };
            let reason = rest[j..]
                .rsplit_once(" (")
                .filter(|(_, t)| t.ends_with(" in total)"))
                .map_or(&rest[j..], |(r, _)| r);
            *out.entry((who.to_string(), reason.to_string()))
                .or_insert(0) += 1;
        }
    }
    out
}

/// xorshift64*: reproducible noise without a dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next() as u8).collect()
    }
}

/// Kinds of hostile datagrams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum Kind {
    /// Random bytes containing no start marker.
    Garbage,
    /// A valid frame cut short.
    Truncated,
    /// A valid frame with a flipped CRC byte.
    BadCrc,
    /// Valid frames from or to the wrong ids.
    WrongIds,
    /// NaN / infinite fields in mocap, telemetry or setpoints.
    NonFinite,
    /// Absurd timestamps (mocap to fly; setpoints with absurd time and a bad mask to the SITL).
    AbsurdTime,
    /// Datagrams over the 8 KiB limit.
    Oversize,
    /// Bursts of valid frames from another address, as fast as the socket takes them.
    Flood,
}

const KINDS: [(Kind, usize); 8] = [
    (Kind::Garbage, 15_000),
    (Kind::Truncated, 15_000),
    (Kind::BadCrc, 15_000),
    (Kind::WrongIds, 15_000),
    (Kind::NonFinite, 15_000),
    (Kind::AbsurdTime, 10_000),
    (Kind::Oversize, 3_000),
    (Kind::Flood, 12_000),
];

fn valid_frame(rng: &mut Rng, to_fly: bool) -> Vec<u8> {
    if to_fly {
        match rng.below(3) {
            0 => encode_v2(&header(200, 1), &mocap(unix_us(), [0.0, 0.0, -1.5])),
            1 => encode_v2(&header(1, 1), &attitude(0.0)),
            _ => encode_v2(&header(1, 1), &slung::link::messages::gcs_heartbeat()),
        }
    } else {
        encode_v2(&header(255, 190), &setpoint(0.0, 0.79))
    }
}

/// One hostile datagram of `kind` for fly (`to_fly`) or the SITL.
fn hostile(rng: &mut Rng, kind: Kind, to_fly: bool) -> Vec<u8> {
    match kind {
        Kind::Garbage => {
            let n = 1 + rng.below(200) as usize;
            rng.bytes(n)
                .into_iter()
                .map(|b| if b == 0xFD || b == 0xFE { b & 0x7F } else { b })
                .collect()
        }
        Kind::Truncated => {
            let f = valid_frame(rng, to_fly);
            let keep = 1 + rng.below(f.len() as u64 - 1) as usize;
            f[..keep].to_vec()
        }
        Kind::BadCrc => {
            let mut f = valid_frame(rng, to_fly);
            let n = f.len();
            f[n - 1 - rng.below(2) as usize] ^= 1 + rng.below(255) as u8;
            f
        }
        Kind::WrongIds => {
            if to_fly {
                if rng.below(2) == 0 {
                    encode_v2(&header(201, 1), &mocap(unix_us(), [1.0, 0.0, -1.5]))
                } else {
                    encode_v2(&header(42, 1), &attitude(0.3))
                }
            } else if rng.below(2) == 0 {
                // Addressed to system 99 (a LAND command, a setpoint).
                let mut m = setpoint(1.0, 0.2);
                if let MavMessage::SET_ATTITUDE_TARGET(d) = &mut m {
                    d.target_system = 99;
                }
                encode_v2(&header(255, 190), &m)
            } else {
                // From system 77, not in gcs_sysids.
                encode_v2(&header(77, 190), &setpoint(1.0, 0.2))
            }
        }
        Kind::NonFinite => {
            let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][rng.below(3) as usize];
            if to_fly {
                match rng.below(3) {
                    0 => encode_v2(&header(200, 1), &mocap(unix_us(), [bad, 0.0, -1.5])),
                    1 => encode_v2(&header(1, 1), &attitude(bad)),
                    _ => encode_v2(
                        &header(1, 1),
                        &MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA {
                            time_boot_ms: 1000,
                            x: 0.0,
                            y: bad,
                            z: -1.5,
                            vx: 0.0,
                            vy: 0.0,
                            vz: 0.0,
                        }),
                    ),
                }
            } else {
                encode_v2(&header(255, 190), &setpoint(bad, 0.79))
            }
        }
        Kind::AbsurdTime => {
            if to_fly {
                // Far ahead of the mocap clock: the end of time, or a day ahead.
                let us = if rng.below(2) == 0 {
                    u64::MAX
                } else {
                    unix_us() + 86_400_000_000
                };
                encode_v2(
                    &header(200, 1 + rng.below(2) as u8),
                    &mocap(us, [1.0, 0.0, -1.5]),
                )
            } else {
                let mut m = setpoint(0.0, 0.79);
                if let MavMessage::SET_ATTITUDE_TARGET(d) = &mut m {
                    d.time_boot_ms = u32::MAX;
                    d.type_mask = apm::AttitudeTargetTypemask::empty();
                }
                encode_v2(&header(255, 190), &m)
            }
        }
        Kind::Oversize => {
            let n = 8 * 1024 + 1 + rng.below(4096) as usize;
            rng.bytes(n)
        }
        Kind::Flood => valid_frame(rng, to_fly),
    }
}

/// Hostile datagrams, each with its kind.
type Datagrams = Vec<(Kind, Vec<u8>)>;

/// The steady datagrams (shuffled) and the flood for fly (`to_fly`) or the SITL.
fn schedule(seed: u64, to_fly: bool) -> (Datagrams, Vec<Vec<u8>>) {
    let mut rng = Rng(seed);
    let mut steady = Vec::new();
    let mut flood = Vec::new();
    for (k, n) in KINDS {
        for _ in 0..n {
            let d = hostile(&mut rng, k, to_fly);
            if k == Kind::Flood {
                flood.push(d);
            } else {
                steady.push((k, d));
            }
        }
    }
    // Shuffle (Fisher–Yates).
    for i in (1..steady.len()).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        steady.swap(i, j);
    }
    (steady, flood)
}

/// Send `steady` over `span` from `sock` to `to`, in batches every millisecond, and
/// `flood` from `rogue` in 6 bursts; returns the bytes of garbage sent.
async fn pour(
    sock: Arc<UdpSocket>,
    rogue: UdpSocket,
    to: SocketAddr,
    steady: Datagrams,
    flood: Vec<Vec<u8>>,
    span: Duration,
) -> u64 {
    let ticks = span.as_millis() as usize;
    let per_tick = steady.len().div_ceil(ticks);
    let burst = flood.len().div_ceil(6);
    let mut garbage = 0u64;
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
    let mut floods = flood.chunks(burst);
    for (i, batch) in steady.chunks(per_tick).enumerate() {
        tick.tick().await;
        for (k, d) in batch {
            if *k == Kind::Garbage {
                garbage += d.len() as u64;
            }
            let _ = sock.send_to(d, to).await;
        }
        if i % (ticks / 6).max(1) == ticks / 12 {
            if let Some(b) = floods.next() {
                for d in b {
                    let _ = rogue.send_to(d, to).await;
                }
            }
        }
    }
    for b in floods {
        for d in b {
            let _ = rogue.send_to(d, to).await;
        }
    }
    garbage
}

/// The soak: fly (MPC, riccati) hovers the airborne SITL for 30 s through the proxy; from
/// 4 s to 26 s each process gets 10⁵ hostile datagrams (88 000 steady, shuffled, about 4
/// per ms from the pinned address; 12 000 in six floods from another address). Both stay
/// alive and fly on: the setpoint rate at the SITL stays within 5 % of 80 Hz, the hover
/// within 5 cm (estimated and true), and every kind is counted. About 31 s of wall time;
/// no other test of this module runs beside it (see [`REAL_TIME`]). Run it by itself with
/// `cargo test --release --test system security::soak -- --nocapture`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn soak_1e5_hostile_datagrams_to_each_process_while_flying() {
    let _alone = REAL_TIME.write().await;
    let _ = tracing_subscriber::fmt()
        .with_writer(Capture)
        .with_ansi(false)
        .with_max_level(tracing::Level::WARN)
        .try_init();
    let log_from = LOG.lock().unwrap().len();
    let started = Instant::now();
    let mut sitl = airborne();
    sitl.autopilot.gcs_sysids = vec![255];
    let rig = rig(sitl, None).await;
    let (fly_steady, fly_flood) = schedule(0x5eed_f1e5, true);
    let (sitl_steady, sitl_flood) = schedule(0x5eed_5172, false);
    let count = |v: &[(Kind, Vec<u8>)], k: Kind| v.iter().filter(|(x, _)| *x == k).count() as u64;
    let n_fly: std::collections::BTreeMap<Kind, u64> = KINDS
        .iter()
        .map(|(k, _)| (*k, count(&fly_steady, *k)))
        .collect();
    let n_sitl: std::collections::BTreeMap<Kind, u64> = KINDS
        .iter()
        .map(|(k, _)| (*k, count(&sitl_steady, *k)))
        .collect();
    let (n_fly_flood, n_sitl_flood) = (fly_flood.len() as u64, sitl_flood.len() as u64);
    let proxy = rig.proxy.clone();
    let sitl_addr = rig.sitl_addr;
    let fly_addr_rx = rig.fly_address();
    const FLIGHT_S: f64 = 30.0;
    const INJECT_FROM_S: f64 = 4.0;
    const INJECT_S: f64 = 22.0;
    let inject = async {
        let fly_addr = fly_addr_rx.await;
        tokio::time::sleep(Duration::from_secs_f64(INJECT_FROM_S)).await;
        let r1 = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let r2 = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let span = Duration::from_secs_f64(INJECT_S);
        let t = Instant::now();
        let (g_fly, g_sitl) = tokio::join!(
            tokio::spawn(pour(
                proxy.clone(),
                r1,
                fly_addr,
                fly_steady,
                fly_flood,
                span
            )),
            tokio::spawn(pour(
                proxy.clone(),
                r2,
                sitl_addr,
                sitl_steady,
                sitl_flood,
                span
            )),
        );
        (g_fly.unwrap(), g_sitl.unwrap(), t.elapsed().as_secs_f64())
    };
    let (report, (g_fly, g_sitl, poured_s)) = tokio::join!(
        fly_through(
            &rig,
            ControllerKind::Mpc,
            Box::new(Hover::default()),
            FLIGHT_S,
            None
        ),
        inject
    );
    let sitl_stats = rig.sitl_link.stats();
    let snaps = rig.finish().await;
    let r = &report;
    let wall = started.elapsed().as_secs_f64();
    let last = snaps.last().unwrap();
    let c = last.counters;
    let f = &r.link;
    let j = &r.rejected;
    eprintln!("soak: wall {wall:.1} s, poured in {poured_s:.1} s");
    eprintln!("to fly:  {n_fly:?} + flood {n_fly_flood}, garbage bytes {g_fly}");
    eprintln!("to sitl: {n_sitl:?} + flood {n_sitl_flood}, garbage bytes {g_sitl}");
    eprintln!("fly link {f:?}\nfly rejected {j:?}");
    eprintln!("sitl link {sitl_stats:?}\nsitl autopilot {c:?}");
    // Both alive: fly flew to the end and handed over; the SITL answered to the end.
    assert!(phases(r).contains(&Phase::Track), "{:?}", r.phases);
    assert!(r.failsafe.is_none(), "{:?}", r.failsafe);
    assert!(r.session.contains("HandedOver(Hold)"), "{}", r.session);
    assert_eq!(last.mode, FlightMode::Hold);
    assert!(last.t > FLIGHT_S, "the SITL ran to the end: {}", last.t);
    // Setpoint rate at the SITL, over the injection window (plant time = wall time since
    // the SITL started, which is just before fly): within 5 % of 80 Hz.
    let obeyed_at = |t: f64| {
        snaps
            .iter()
            .find(|s| s.t >= t)
            .map(|s| s.counters.setpoints_obeyed)
            .unwrap()
    };
    let (ta, tb) = (INJECT_FROM_S + 1.0, INJECT_FROM_S + INJECT_S);
    let rate = (obeyed_at(tb) - obeyed_at(ta)) as f64 / (tb - ta);
    let worst = worst_tracking(r, ta);
    let truth = (last.state.r - Hover::default().position(0.0)).norm();
    eprintln!(
        "setpoint rate at the SITL {rate:.2} Hz; worst estimated tracking error {worst:.4} m; true error at the end {truth:.4} m; overruns {}",
        r.overruns
    );
    assert!((rate - 80.0).abs() <= 4.0, "setpoint rate {rate} Hz");
    assert!(worst < 0.05, "estimated tracking error {worst} m");
    assert!(truth < 0.05, "true position error at the end {truth} m");
    // Rejections counted, by kind where the kind maps onto one counter: at least 95 % of
    // what was sent (the loopback drops a little while a flood fills the socket buffer),
    // and for one-to-one counters no more than was sent. Bad-CRC and truncated frames may
    // count more than once (a start marker inside the payload is scanned as a new
    // candidate); garbage bytes also come from those scans.
    let k = |m: &std::collections::BTreeMap<Kind, u64>, x: Kind| m[&x];
    let at_least = |got: u64, sent: u64, what: &str| {
        assert!(
            got as f64 >= 0.95 * sent as f64,
            "{what}: {got} counted of {sent} sent"
        );
    };
    let about = |got: u64, sent: u64, what: &str| {
        at_least(got, sent, what);
        assert!(got <= sent, "{what}: {got} counted of {sent} sent");
    };
    at_least(f.garbage_bytes, g_fly, "garbage bytes to fly");
    at_least(
        sitl_stats.garbage_bytes,
        g_sitl,
        "garbage bytes to the SITL",
    );
    at_least(f.truncated, k(&n_fly, Kind::Truncated), "truncated to fly");
    at_least(
        sitl_stats.truncated,
        k(&n_sitl, Kind::Truncated),
        "truncated to the SITL",
    );
    at_least(f.bad_crc, k(&n_fly, Kind::BadCrc), "bad CRC to fly");
    at_least(
        sitl_stats.bad_crc,
        k(&n_sitl, Kind::BadCrc),
        "bad CRC to the SITL",
    );
    about(f.oversize, k(&n_fly, Kind::Oversize), "oversize to fly");
    about(
        sitl_stats.oversize,
        k(&n_sitl, Kind::Oversize),
        "oversize to the SITL",
    );
    about(
        j.mocap_sender + j.vehicle_sender,
        k(&n_fly, Kind::WrongIds),
        "wrong ids to fly",
    );
    about(
        c.rejected_sender + c.rejected_target,
        k(&n_sitl, Kind::WrongIds),
        "wrong ids to the SITL",
    );
    about(
        j.invalid_fields,
        k(&n_fly, Kind::NonFinite),
        "NaN/inf to fly",
    );
    about(
        j.implausible_time,
        k(&n_fly, Kind::AbsurdTime),
        "absurd stamps to fly",
    );
    about(
        c.rejected_setpoint,
        k(&n_sitl, Kind::NonFinite) + k(&n_sitl, Kind::AbsurdTime),
        "NaN/inf and absurd setpoints to the SITL",
    );
    // The flood: the kernel drops what does not fit the socket buffer; everything that got
    // through was counted (fly refuses each delivered unpinned frame; the SITL's link drops
    // each one).
    assert!(j.unpinned > 0 && j.unpinned <= n_fly_flood);
    assert_eq!(j.unpinned, f.from_unpinned);
    assert!(sitl_stats.dropped_unpinned > 0 && sitl_stats.dropped_unpinned <= n_sitl_flood);
    assert_eq!(sitl_stats.dropped_unpinned, sitl_stats.from_unpinned);
    eprintln!(
        "flood received: fly {} of {n_fly_flood}, sitl {} of {n_sitl_flood}",
        j.unpinned, sitl_stats.dropped_unpinned
    );
    // Rate-limited logs: every reason was reported, at most once at first and then once
    // per 5 s (plus one for a period cut by the start): some tens of lines for 2 × 10⁵
    // rejections.
    let lines = rejection_lines(&LOG.lock().unwrap()[log_from..]);
    let total: u64 = lines.values().sum();
    eprintln!("rejection log: {total} lines\n{lines:#?}");
    let max_per_reason = 2 + (wall / 5.0).floor() as u64;
    for ((who, reason), n) in &lines {
        assert!(
            *n <= max_per_reason,
            "{who}: {n} lines for `{reason}` in {wall:.0} s"
        );
    }
    let logged = |who: &str, reason: &str| lines.contains_key(&(who.into(), reason.into()));
    for reason in [
        "frame with a bad CRC",
        "truncated frame",
        "oversize datagram",
        "bytes of garbage (no MAVLink start marker)",
        "pose from a sender other than the configured mocap ids",
        "message with invalid fields (NaN, infinity, out of range)",
        "mocap sample with an implausible timestamp",
        "frame from an address other than the pinned peer",
    ] {
        assert!(
            logged("fly", reason),
            "fly never logged `{reason}`: {lines:?}"
        );
    }
    // Other systems' vehicle messages are the ordinary traffic of a routed link (a
    // payload's own autopilot, a second GCS): counted, logged once per system id, never
    // in the rate-limited warnings.
    assert!(
        !logged(
            "fly",
            "vehicle message from a system other than the autopilot"
        ),
        "{lines:?}"
    );
    for reason in [
        "frame with a bad CRC",
        "truncated frame",
        "oversize datagram",
        "command or setpoint from a system not in gcs_sysids",
        "command or setpoint addressed to another system or component",
        "setpoint with an unsupported type_mask or non-finite fields",
        "frame from an address other than the pinned GCS",
    ] {
        assert!(
            logged("sitl", reason),
            "the SITL never logged `{reason}`: {lines:?}"
        );
    }
}
