//! The SITL server over real UDP on an ephemeral port, with a tiny client: heartbeat at
//! 1 Hz with the right fields, ATTITUDE at ≥ 50 Hz, mocap at 200 Hz with plant-time stamps
//! that advance by exactly one mocap period, and a command round trip.

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavCmd, MavMessage, MavResult, MavType};
use mavlink::MavHeader;
use slung::link::frame::{encode_v2, parse_frame};
use slung::sitl::server::{Server, ServerOptions};
use slung::sitl::SitlConfig;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;

struct Rx {
    wall: f64,
    header: MavHeader,
    msg: MavMessage,
}

async fn collect(
    sock: &UdpSocket,
    secs: f64,
    t0: Instant,
    into: &mut Vec<Rx>,
) -> std::net::SocketAddr {
    let mut buf = vec![0u8; 2048];
    let mut from = None;
    let end = Instant::now() + Duration::from_secs_f64(secs);
    while let Ok(Ok((n, addr))) =
        tokio::time::timeout_at(end.into(), sock.recv_from(&mut buf)).await
    {
        from = Some(addr);
        let f = parse_frame(&buf[..n]).expect("every datagram is one valid frame");
        let msg = f.decode().expect("decodes");
        into.push(Rx {
            wall: t0.elapsed().as_secs_f64(),
            header: f.header,
            msg,
        });
    }
    from.expect("received something")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sitl_over_udp_heartbeat_attitude_mocap_and_command() {
    let client = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = client.local_addr().unwrap().port();
    let opts = ServerOptions {
        link: format!("udpout:127.0.0.1:{port}"),
        ..ServerOptions::default()
    };
    let server = Server::bind(SitlConfig::default(), opts).await.unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let t0 = Instant::now();
    let task = tokio::spawn(server.run(async {
        let _ = stop_rx.await;
    }));
    let mut rx = Vec::new();
    let sitl_addr = collect(&client, 3.2, t0, &mut rx).await;

    // HEARTBEAT: ~1 Hz, PX4 quadrotor, sysid 1 compid 1, custom mode enabled, disarmed.
    let hb: Vec<_> = rx
        .iter()
        .filter_map(|r| match &r.msg {
            MavMessage::HEARTBEAT(h) => Some((r.wall, r.header, h.clone())),
            _ => None,
        })
        .collect();
    assert!(
        (3..=4).contains(&hb.len()),
        "{} heartbeats in 3.2 s",
        hb.len()
    );
    for (_, h, m) in &hb {
        assert_eq!((h.system_id, h.component_id), (1, 1));
        assert_eq!(m.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
        assert_eq!(m.mavtype, MavType::MAV_TYPE_QUADROTOR);
        assert_eq!(m.base_mode.bits(), 1);
        assert_eq!(m.custom_mode, 3 << 16);
    }
    for w in hb.windows(2) {
        let dt = w[1].0 - w[0].0;
        assert!((0.8..1.2).contains(&dt), "heartbeat interval {dt}");
    }

    // ATTITUDE: ≥ 50 Hz on the wall clock (within scheduling), exactly 50 Hz in stamps.
    let att: Vec<_> = rx
        .iter()
        .filter_map(|r| match &r.msg {
            MavMessage::ATTITUDE(a) => Some((r.wall, a.time_boot_ms)),
            _ => None,
        })
        .collect();
    let span = att.last().unwrap().0 - att[0].0;
    let wall_rate = (att.len() - 1) as f64 / span;
    assert!(wall_rate > 48.0, "ATTITUDE at {wall_rate} Hz");
    let stamp_rate = (att.len() - 1) as f64 / ((att.last().unwrap().1 - att[0].1) as f64 / 1e3);
    assert!((stamp_rate - 50.0).abs() < 0.1, "stamp rate {stamp_rate}");

    // Mocap: both bodies, sysid 200, stamps advancing by exactly 5 ms of plant time, and
    // plant time keeping pace with the wall clock.
    for comp in [1u8, 2] {
        let m: Vec<_> = rx
            .iter()
            .filter(|r| r.header.system_id == 200 && r.header.component_id == comp)
            .filter_map(|r| match &r.msg {
                MavMessage::ATT_POS_MOCAP(m) => Some((r.wall, m.time_usec)),
                _ => None,
            })
            .collect();
        assert!(
            m.len() > 550,
            "mocap body {comp}: {} samples in 3.2 s",
            m.len()
        );
        for w in m.windows(2) {
            assert_eq!(w[1].1 - w[0].1, 5000, "mocap stamps one period apart");
        }
        let wall = m.last().unwrap().0 - m[0].0;
        let plant = (m.last().unwrap().1 - m[0].1) as f64 / 1e6;
        assert!(
            (plant - wall).abs() < 0.05 * wall,
            "plant {plant} s vs wall {wall} s"
        );
        let rate = (m.len() - 1) as f64 / wall;
        assert!((rate - 200.0).abs() < 20.0, "mocap rate {rate}");
    }

    // A command round trip: ARM → COMMAND_ACK accepted, then an armed heartbeat.
    let gcs = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let arm = slung::link::messages::arm_disarm(
        slung::link::messages::Target {
            system: 1,
            component: 1,
        },
        true,
    );
    client
        .send_to(&encode_v2(&gcs, &arm), sitl_addr)
        .await
        .unwrap();
    let mut rx2 = Vec::new();
    collect(&client, 1.3, t0, &mut rx2).await;
    let ack = rx2.iter().find_map(|r| match &r.msg {
        MavMessage::COMMAND_ACK(a) => Some(a.clone()),
        _ => None,
    });
    let ack = ack.expect("COMMAND_ACK");
    assert_eq!(ack.command, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    assert_eq!(ack.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(rx2
        .iter()
        .any(|r| matches!(&r.msg, MavMessage::HEARTBEAT(h) if h.base_mode.bits() & 128 != 0)));

    stop_tx.send(()).unwrap();
    let sim = tokio::time::timeout(Duration::from_secs(2), task)
        .await
        .expect("server stops on its shutdown future")
        .unwrap()
        .unwrap();
    assert!(sim.autopilot().armed());
    assert!(sim.time() > 4.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_at_speed_4_with_separate_mocap_link() {
    let vehicle = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mocap = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut cfg = SitlConfig::default();
    cfg.autopilot.personality = slung::sitl::Personality::Ardupilot;
    cfg.speed = 4.0;
    let opts = ServerOptions {
        link: format!("udpout:{}", vehicle.local_addr().unwrap()),
        mocap_out: Some(format!("udpout:{}", mocap.local_addr().unwrap())),
        ..ServerOptions::default()
    };
    let server = Server::bind(cfg, opts).await.unwrap();
    let t0 = Instant::now();
    let task = tokio::spawn(server.run(tokio::time::sleep(Duration::from_millis(1600))));
    let mut rx_v = Vec::new();
    let mut rx_m = Vec::new();
    let (a, b) = tokio::join!(
        collect(&vehicle, 1.5, t0, &mut rx_v),
        collect(&mocap, 1.5, t0, &mut rx_m)
    );
    let _ = (a, b);
    let sim = task.await.unwrap().unwrap();
    // 1.5 s wall = 6 s plant: about 6 ArduPilot heartbeats (STABILIZE = 0).
    let hb: Vec<_> = rx_v
        .iter()
        .filter_map(|r| match &r.msg {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        })
        .collect();
    assert!((5..=7).contains(&hb.len()), "{} heartbeats", hb.len());
    assert!(hb
        .iter()
        .all(|h| h.autopilot == MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA && h.custom_mode == 0));
    // Mocap only on its own link; its stamps run at 4× the wall clock.
    assert!(!rx_v
        .iter()
        .any(|r| matches!(r.msg, MavMessage::ATT_POS_MOCAP(_))));
    let m: Vec<_> = rx_m
        .iter()
        .filter(|r| r.header.component_id == 1)
        .filter_map(|r| match &r.msg {
            MavMessage::ATT_POS_MOCAP(m) => Some((r.wall, m.time_usec)),
            _ => None,
        })
        .collect();
    let wall = m.last().unwrap().0 - m[0].0;
    let plant = (m.last().unwrap().1 - m[0].1) as f64 / 1e6;
    assert!((plant / wall - 4.0).abs() < 0.3, "speed {}", plant / wall);
    assert!(sim.time() > 5.5);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udpin_sitl_pins_the_first_client_and_ignores_others() {
    let opts = ServerOptions {
        link: "udpin:127.0.0.1:0".to_string(),
        ..ServerOptions::default()
    };
    let server = Server::bind(SitlConfig::default(), opts).await.unwrap();
    let addr = server.local_addr().unwrap();
    let state = server.subscribe();
    let task = tokio::spawn(server.run(tokio::time::sleep(Duration::from_millis(1500))));
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let rogue = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hdr = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let hb = slung::link::messages::gcs_heartbeat();
    gcs.send_to(&encode_v2(&hdr, &hb), addr).await.unwrap();
    let t0 = Instant::now();
    let mut rx = Vec::new();
    // A rogue sender's ARM (same sysid even) from another address is ignored.
    let arm = slung::link::messages::arm_disarm(
        slung::link::messages::Target {
            system: 1,
            component: 1,
        },
        true,
    );
    tokio::time::sleep(Duration::from_millis(100)).await;
    rogue.send_to(&encode_v2(&hdr, &arm), addr).await.unwrap();
    collect(&gcs, 1.0, t0, &mut rx).await;
    assert!(rx.iter().any(|r| matches!(r.msg, MavMessage::HEARTBEAT(_))));
    assert!(!rx
        .iter()
        .any(|r| matches!(r.msg, MavMessage::COMMAND_ACK(_))));
    assert!(!state.borrow().armed);
    let sim = task.await.unwrap().unwrap();
    assert!(!sim.autopilot().armed());
}
