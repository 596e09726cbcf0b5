//! Connections over real loopback sockets on ephemeral ports: peer pinning (a second sender
//! cannot redirect the command stream), hostile bytes (counted, skipped, the reader keeps
//! going), udpout↔udpin, TCP with split and garbage-laden streams, and MAVLink 2 signing.

use std::net::{SocketAddr, UdpSocket as StdUdp};
use std::time::Duration;

use slung::link::conn::{Address, Link, LinkError, LinkOptions, PinPolicy, MAX_DATAGRAM};
use slung::link::dialect::{MavMessage, MavState, MavType};
use slung::link::frame::encode_v2;
use slung::link::messages::{self as m, AutopilotKind, Target};
use slung::link::signing::{SigningConfig, SigningKey, UnsignedPolicy};
use slung::link::MavHeader;
use tokio::time::timeout;

const T: Duration = Duration::from_secs(2);

fn px4_heartbeat() -> MavMessage {
    m::autopilot_heartbeat(&m::AutopilotStatus {
        autopilot: AutopilotKind::Px4,
        vehicle_type: MavType::MAV_TYPE_QUADROTOR,
        armed: false,
        custom_mode: 0,
        system_status: MavState::MAV_STATE_STANDBY,
    })
}

fn frame(sysid: u8, compid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    encode_v2(
        &MavHeader {
            system_id: sysid as u32,
            component_id: compid,
            sequence: seq,
        },
        msg,
    )
}

fn peer_socket() -> StdUdp {
    let s = StdUdp::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    s
}

async fn gcs_link() -> (Link, SocketAddr) {
    let link = Link::open("udpin:127.0.0.1:0").await.unwrap();
    let addr = link.local_addr().unwrap();
    (link, addr)
}

fn setpoint() -> MavMessage {
    m::RateThrustCommand::new(0.1, 0.0, 0.0, 0.5, &m::CommandLimits::default())
        .unwrap()
        .to_message(
            Target {
                system: 1,
                component: 1,
            },
            0,
        )
}

#[tokio::test]
async fn second_sender_cannot_redirect_the_command_stream() {
    let (gcs, addr) = gcs_link().await;
    let vehicle = peer_socket();
    let rogue = peer_socket();

    // Before any autopilot heartbeat there is nobody to command.
    assert!(matches!(
        gcs.send(255, 190, &m::gcs_heartbeat()).await,
        Err(LinkError::NoPeer(_))
    ));
    // A GCS heartbeat from the rogue does not pin it.
    rogue
        .send_to(&frame(250, 190, 0, &m::gcs_heartbeat()), addr)
        .unwrap();
    let r = timeout(T, gcs.recv()).await.unwrap().unwrap();
    assert!(!r.from_peer);
    // Before any peer is pinned: counted apart (traffic before the first heartbeat).
    assert!(r.before_pin);
    assert_eq!(gcs.peer(), None);

    // The vehicle's heartbeat pins it.
    vehicle
        .send_to(&frame(1, 1, 0, &px4_heartbeat()), addr)
        .unwrap();
    let r = timeout(T, gcs.recv()).await.unwrap().unwrap();
    assert!(r.from_peer);
    assert_eq!(gcs.peer(), Some(vehicle.local_addr().unwrap()));

    // The rogue now sends an autopilot heartbeat and a mocap sample: delivered, flagged, and
    // the peer stays.
    rogue
        .send_to(&frame(1, 1, 1, &px4_heartbeat()), addr)
        .unwrap();
    let mocap = m::att_pos_mocap(1, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0]).unwrap();
    rogue.send_to(&frame(200, 1, 2, &mocap), addr).unwrap();
    let mut got = Vec::new();
    for _ in 0..2 {
        let r = timeout(T, gcs.recv()).await.unwrap().unwrap();
        assert!(!r.from_peer && !r.before_pin);
        assert_eq!(r.addr, Some(rogue.local_addr().unwrap()));
        got.push(r.inbound().unwrap().unwrap());
    }
    assert!(matches!(got[1], m::Inbound::Mocap(s) if (s.sysid, s.compid) == (200, 1)));
    assert_eq!(gcs.peer(), Some(vehicle.local_addr().unwrap()));

    // Commands go to the vehicle only.
    let sent = gcs.send(255, 190, &setpoint()).await.unwrap();
    let mut buf = [0u8; 512];
    let (n, from) = vehicle.recv_from(&mut buf).unwrap();
    assert_eq!(from, addr);
    assert_eq!(&buf[..n], &sent[..]);
    assert!(
        rogue.recv_from(&mut buf).is_err(),
        "rogue must receive nothing"
    );

    let s = gcs.stats();
    // The rogue's two frames after the pin; its first, before it, is `before_pin`.
    assert_eq!((s.from_unpinned, s.before_pin), (2, 1));
    assert_eq!(s.rx_ok, 4);
    assert_eq!(s.tx, 1);
}

#[tokio::test]
async fn drop_unpinned_discards_other_senders() {
    let link = Link::open_with(
        "udpin:127.0.0.1:0",
        LinkOptions {
            drop_unpinned: true,
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let addr = link.local_addr().unwrap();
    let vehicle = peer_socket();
    let rogue = peer_socket();
    vehicle
        .send_to(&frame(1, 1, 0, &px4_heartbeat()), addr)
        .unwrap();
    timeout(T, link.recv()).await.unwrap().unwrap();
    rogue
        .send_to(&frame(1, 1, 0, &px4_heartbeat()), addr)
        .unwrap();
    vehicle.send_to(&frame(1, 1, 1, &setpoint()), addr).unwrap();
    let r = timeout(T, link.recv()).await.unwrap().unwrap();
    assert_eq!(r.header.sequence, 1, "the rogue's frame was dropped");
    assert_eq!(link.stats().dropped_unpinned, 1);
}

#[tokio::test]
async fn garbage_does_not_kill_the_reader() {
    let (gcs, addr) = gcs_link().await;
    let vehicle = peer_socket();
    let hb = frame(1, 1, 0, &px4_heartbeat());

    // 1: pure garbage without markers.
    vehicle.send_to(&[0x11u8; 300], addr).unwrap();
    // 2: a frame with a flipped payload byte (bad CRC).
    let mut bad = hb.clone();
    bad[12] ^= 0x40;
    vehicle.send_to(&bad, addr).unwrap();
    // 3: a truncated frame.
    vehicle.send_to(&hb[..hb.len() - 3], addr).unwrap();
    // 4: an oversize datagram.
    vehicle
        .send_to(&vec![0xFDu8; MAX_DATAGRAM + 1], addr)
        .unwrap();
    // 5: a frame with an unknown message id (60000).
    let mut unk = hb.clone();
    unk[7] = 0x60;
    unk[8] = 0xEA;
    vehicle.send_to(&unk, addr).unwrap();
    // 6: a frame with a valid CRC but an invalid enum value (MAV_TYPE 250): parse error.
    let mut bad_enum = hb.clone();
    bad_enum[10 + 4] = 250;
    let crc = slung::link::frame::crc16(&bad_enum[1..10 + 9], 50);
    bad_enum[19..21].copy_from_slice(&crc.to_le_bytes());
    vehicle.send_to(&bad_enum, addr).unwrap();
    // 7: garbage, a valid frame, garbage, a second valid frame, in one datagram.
    let mut mixed = vec![0x00, 0x01, 0xFD, 0x02];
    mixed.extend_from_slice(&hb);
    mixed.extend_from_slice(&[0xFE, 0x33, 0x44]);
    mixed.extend_from_slice(&frame(1, 1, 9, &setpoint()));
    vehicle.send_to(&mixed, addr).unwrap();

    let a = timeout(T, gcs.recv()).await.unwrap().unwrap();
    let b = timeout(T, gcs.recv()).await.unwrap().unwrap();
    assert!(matches!(a.msg, MavMessage::HEARTBEAT(_)));
    assert_eq!(a.raw, hb);
    assert!(matches!(b.msg, MavMessage::SET_ATTITUDE_TARGET(_)));
    assert_eq!(b.header.sequence, 9);

    let s = gcs.stats();
    assert_eq!(s.rx_ok, 2);
    assert_eq!(s.oversize, 1);
    assert!(s.bad_crc >= 1, "{s:?}");
    assert!(s.truncated >= 1, "{s:?}");
    assert!(s.unknown_msg >= 1, "{s:?}");
    assert_eq!(s.parse_errors, 1, "{s:?}");
    assert!(s.garbage_bytes >= 300, "{s:?}");
    assert_eq!(
        s.rejected(),
        s.bad_crc + s.truncated + s.unknown_msg + s.parse_errors + s.oversize + s.bad_flags
    );

    // And it still works after all that.
    vehicle
        .send_to(&frame(1, 1, 10, &px4_heartbeat()), addr)
        .unwrap();
    let c = timeout(T, gcs.recv()).await.unwrap().unwrap();
    assert_eq!(c.header.sequence, 10);
}

#[tokio::test]
async fn udpout_talks_to_udpin_both_ways() {
    let gcs = Link::open_with(
        "udpin:127.0.0.1:0",
        LinkOptions {
            pin: PinPolicy::FirstAutopilotHeartbeat,
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let sitl = Link::open(&format!("udpout:{gcs_addr}")).await.unwrap();
    assert_eq!(sitl.peer(), Some(gcs_addr));

    let raw = sitl.send(1, 1, &px4_heartbeat()).await.unwrap();
    let r = timeout(T, gcs.recv()).await.unwrap().unwrap();
    assert_eq!(r.raw, raw);
    assert_eq!(r.header.sequence, 0);
    assert_eq!(
        gcs.peer(),
        sitl.local_addr()
            .map(|a| SocketAddr::new("127.0.0.1".parse().unwrap(), a.port()))
    );

    let sent = gcs.send(255, 190, &setpoint()).await.unwrap();
    let r = timeout(T, sitl.recv()).await.unwrap().unwrap();
    assert!(r.from_peer);
    assert_eq!(r.raw, sent);
    let MavMessage::SET_ATTITUDE_TARGET(d) = r.msg else {
        panic!()
    };
    assert_eq!(d.type_mask.bits(), 128);
    // Sequence numbers increase per link.
    sitl.send(1, 1, &px4_heartbeat()).await.unwrap();
    let r = timeout(T, gcs.recv()).await.unwrap().unwrap();
    assert_eq!(r.header.sequence, 1);
}

#[tokio::test]
async fn tcpout_reads_split_and_dirty_streams() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tokio::spawn(async move {
        let (mut s, _) = listener.accept().await.unwrap();
        let hb = frame(1, 1, 5, &px4_heartbeat());
        let mut stream = vec![0x55, 0xFD, 0x01];
        stream.extend_from_slice(&hb);
        stream.extend_from_slice(&[0xAA; 10]);
        stream.extend_from_slice(&frame(1, 1, 6, &px4_heartbeat()));
        // Dribble it out a few bytes at a time.
        for chunk in stream.chunks(3) {
            s.write_all(chunk).await.unwrap();
            s.flush().await.unwrap();
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let mut got = vec![0u8; 64];
        let n = s.read(&mut got).await.unwrap();
        got.truncate(n);
        got
    });
    let link = Link::open(&format!("tcpout:{addr}")).await.unwrap();
    let a = timeout(T, link.recv()).await.unwrap().unwrap();
    let b = timeout(T, link.recv()).await.unwrap().unwrap();
    assert_eq!((a.header.sequence, b.header.sequence), (5, 6));
    let sent = link.send(255, 190, &m::gcs_heartbeat()).await.unwrap();
    let got = timeout(T, server).await.unwrap().unwrap();
    assert_eq!(got, sent);
    assert!(link.stats().garbage_bytes >= 11);
}

fn signing(key: u8, unsigned: UnsignedPolicy) -> LinkOptions {
    LinkOptions {
        signing: Some(SigningConfig {
            key: SigningKey([key; 32]),
            link_id: 7,
            unsigned,
        }),
        pin: PinPolicy::FirstFrame,
        ..Default::default()
    }
}

#[tokio::test]
async fn signing_accepts_signed_rejects_unsigned_wrong_key_and_replay() {
    let sitl = Link::open_with("udpin:127.0.0.1:0", signing(0x42, UnsignedPolicy::Reject))
        .await
        .unwrap();
    let addr = sitl.local_addr().unwrap();
    let good = Link::open_with(
        &format!("udpout:{addr}"),
        signing(0x42, UnsignedPolicy::Reject),
    )
    .await
    .unwrap();
    let wrong = Link::open_with(
        &format!("udpout:{addr}"),
        signing(0x43, UnsignedPolicy::Reject),
    )
    .await
    .unwrap();
    let plain = Link::open(&format!("udpout:{addr}")).await.unwrap();

    plain.send(255, 190, &setpoint()).await.unwrap();
    wrong.send(255, 190, &setpoint()).await.unwrap();
    let signed = good.send(255, 190, &setpoint()).await.unwrap();
    assert_eq!(signed[2] & 1, 1, "signed flag");
    assert_eq!(signed.len(), 10 + signed[1] as usize + 2 + 13);
    // Replay of the same signed bytes: refused.
    good.send_raw(&signed).await.unwrap();
    // A second signed frame right away has a newer timestamp and is accepted.
    good.send(255, 190, &setpoint()).await.unwrap();

    let a = timeout(T, sitl.recv()).await.unwrap().unwrap();
    assert!(a.signed);
    assert_eq!(a.raw, signed);
    let b = timeout(T, sitl.recv()).await.unwrap().unwrap();
    assert!(b.signed);
    assert_ne!(b.raw, signed);
    let s = sitl.stats();
    assert_eq!(s.unsigned_rejected, 1, "{s:?}");
    assert_eq!(s.bad_signature, 1, "{s:?}");
    assert_eq!(s.replayed, 1, "{s:?}");
    assert_eq!(s.rx_ok, 2, "{s:?}");
}

#[test]
fn addresses_parse_or_say_why_not() {
    assert_eq!(
        Address::parse("udpin:0.0.0.0:14540").unwrap(),
        Address::UdpIn("0.0.0.0:14540".parse().unwrap())
    );
    assert_eq!(
        Address::parse("serial:/dev/ttyUSB0:57600").unwrap(),
        Address::Serial {
            port: "/dev/ttyUSB0".into(),
            baud: 57600
        }
    );
    assert_eq!(
        Address::parse("tcpout:127.0.0.1:5760").unwrap(),
        Address::TcpOut("127.0.0.1:5760".into())
    );
    let e = Address::parse("udp:1.2.3.4:5").unwrap_err().to_string();
    assert!(e.contains("unknown scheme `udp`"), "{e}");
    let e = Address::parse("serial:/dev/ttyUSB0:fast")
        .unwrap_err()
        .to_string();
    assert!(e.contains("baud"), "{e}");
    let e = Address::parse("nonsense").unwrap_err().to_string();
    assert!(e.contains("missing scheme"), "{e}");
}

#[test]
fn signing_keys_parse_from_hex_and_files_and_are_not_printed() {
    let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF";
    let k = SigningKey::from_hex(hex).unwrap();
    assert_eq!(k.0[1], 0x11);
    assert_eq!(k.0[31], 0xFF);
    assert_eq!(format!("{k:?}"), "SigningKey(<redacted>)");
    let e = SigningKey::from_hex("abcd").unwrap_err();
    assert!(e.contains("64 hex digits"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("key");
    std::fs::write(&p, format!("{hex}\n")).unwrap();
    assert_eq!(SigningKey::from_file(&p).unwrap(), k);
    let e = SigningKey::from_file(&dir.path().join("missing")).unwrap_err();
    assert!(e.contains("cannot read signing key file"), "{e}");
}

#[tokio::test]
async fn opening_a_missing_serial_port_says_which() {
    let e = Link::open("serial:/dev/slung-no-such-tty:57600")
        .await
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/dev/slung-no-such-tty") && e.contains("57600"),
        "{e}"
    );
}

#[cfg(unix)]
#[tokio::test]
async fn serial_link_over_a_pseudo_terminal() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio_serial::SerialPort;
    let (mut master, slave) = tokio_serial::SerialStream::pair().expect("pty pair");
    let path = slave.name().expect("pty name");
    let link = Link::open(&format!("serial:{path}:57600")).await.unwrap();
    let mut bytes = vec![0x00, 0xFD, 0x13];
    bytes.extend_from_slice(&frame(1, 1, 3, &px4_heartbeat()));
    master.write_all(&bytes).await.unwrap();
    let r = timeout(T, link.recv()).await.unwrap().unwrap();
    assert_eq!(r.header.sequence, 3);
    assert!(r.addr.is_none());
    let sent = link.send(255, 190, &m::gcs_heartbeat()).await.unwrap();
    let mut got = vec![0u8; sent.len()];
    timeout(T, master.read_exact(&mut got))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(got, sent);
    drop(slave);
}

// Multi-threaded: the fake vehicle's blocking reads must not stall the heartbeat task.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn periodic_heartbeat_starts_once_the_peer_is_pinned() {
    let (gcs, addr) = gcs_link().await;
    let gcs = std::sync::Arc::new(gcs);
    let task = slung::link::conn::spawn_periodic(
        gcs.clone(),
        255,
        190,
        m::gcs_heartbeat(),
        Duration::from_millis(20),
        None,
    );
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(gcs.stats().tx, 0, "no peer, nothing sent");
    let vehicle = peer_socket();
    vehicle
        .send_to(&frame(1, 1, 0, &px4_heartbeat()), addr)
        .unwrap();
    timeout(T, gcs.recv()).await.unwrap().unwrap();
    let mut buf = [0u8; 300];
    let mut seqs = Vec::new();
    for _ in 0..3 {
        let (n, _) = vehicle.recv_from(&mut buf).unwrap();
        let f = slung::link::frame::parse_frame(&buf[..n]).unwrap();
        assert!(matches!(f.decode().unwrap(), MavMessage::HEARTBEAT(_)));
        assert_eq!((f.header.system_id, f.header.component_id), (255, 190));
        seqs.push(f.header.sequence);
    }
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0].wrapping_add(1)),
        "{seqs:?}"
    );
    task.abort();
}
