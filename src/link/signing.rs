//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>): signing of
//! outgoing frames and verification of incoming ones, with the spec's timestamp rules. Owns
//! the key and the per-stream timestamp state; the SHA-256/48 itself is the mavlink crate's
//! (`MAVLinkV2MessageRaw::calculate_signature`, feature `mav2-message-signing`).
//!
//! Why not the crate's `SigningData`: its `sign_message` stamps every frame with the current
//! time without incrementing, so two frames in the same 10 µs tick carry equal timestamps and
//! the second is rejected as a replay by a conforming receiver. Here each signed frame's
//! timestamp is `max(now, last + 1, newest verified timestamp received)`.

use std::collections::HashMap;
use std::time::{SystemTime, UNIX_EPOCH};

use mavlink::MAVLinkV2MessageRaw;

use super::frame::{self, RawFrame, SIGNATURE_LEN};

/// Seconds from the Unix epoch to the signing epoch (2015-01-01 00:00:00 UTC).
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// A new stream's first timestamp may lag our clock by at most one minute (10 µs units).
const NEW_STREAM_MAX_LAG: u64 = 60 * 100_000;
/// RADIO_STATUS, which the spec allows unsigned.
const RADIO_STATUS_ID: u32 = 109;

/// A 32-byte secret key.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SigningKey(<redacted>)")
    }
}

impl SigningKey {
    /// Parse 64 hex digits (surrounding whitespace allowed). The error says what is wrong
    /// (length, or the position of a non-hex character) without echoing the key.
    pub fn from_hex(s: &str) -> Result<Self, String> {
        let s = s.trim();
        if s.len() != 64 {
            return Err(format!(
                "signing key must be 64 hex digits (32 bytes); got {} characters",
                s.chars().count()
            ));
        }
        if let Some(i) = s.bytes().position(|b| !b.is_ascii_hexdigit()) {
            return Err(format!(
                "signing key must be 64 hex digits (32 bytes); character {} is not a hex digit",
                i + 1
            ));
        }
        let mut k = [0u8; 32];
        for (i, byte) in k.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
        }
        Ok(SigningKey(k))
    }

    /// Read a key file holding 64 hex digits. Errors name the file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read signing key file {}: {e}", path.display()))?;
        Self::from_hex(&text).map_err(|e| format!("signing key file {}: {e}", path.display()))
    }

    /// Read the key as 64 hex digits from environment variable `var`. Errors name the
    /// variable; an unset variable is `Ok(None)`.
    pub fn from_env(var: &str) -> Result<Option<Self>, String> {
        match std::env::var(var) {
            Ok(v) => Self::from_hex(&v)
                .map(Some)
                .map_err(|e| format!("environment variable {var}: {e}")),
            Err(std::env::VarError::NotPresent) => Ok(None),
            Err(std::env::VarError::NotUnicode(_)) => Err(format!(
                "environment variable {var}: signing key must be 64 hex digits (32 bytes); got non-UTF-8 bytes"
            )),
        }
    }
}

/// A warning when the key file at `path` can be read by its group or by others (Unix mode
/// bits 0o077); `None` when only the owner can, or on platforms without mode bits.
pub fn key_file_permission_warning(path: &std::path::Path) -> Option<String> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path).ok()?.permissions().mode();
        if mode & 0o077 != 0 {
            return Some(format!(
                "signing key file {} is readable or writable by group or others (mode {:03o}); `chmod 600` it",
                path.display(),
                mode & 0o777
            ));
        }
    }
    #[cfg(not(unix))]
    let _ = path;
    None
}

/// The environment variable holding the signing key as hex, when no key file is given.
pub const KEY_ENV_VAR: &str = "SLUNG_SIGNING_KEY";

/// Link id that `slung fly` stamps on its signed frames unless told otherwise.
pub const FLY_DEFAULT_LINK_ID: u8 = 1;
/// Link id that `slung sitl` stamps on its signed frames unless told otherwise.
pub const SITL_DEFAULT_LINK_ID: u8 = 0;

/// The `[signing]` section of the configuration file: MAVLink 2 signing of `slung fly`'s
/// and `slung sitl`'s links. The command line (`--signing-key-file`, `--signing-link-id`,
/// `--accept-unsigned`) and the environment variable [`KEY_ENV_VAR`] override it. Without
/// a key, links are unsigned and accept unsigned frames.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SigningSettings {
    /// File holding the 32-byte key as 64 hex digits (mode 600); none = no signing unless
    /// the command line or the environment gives a key [-].
    pub key_file: Option<std::path::PathBuf>,
    /// Link id stamped on our signed frames (default 1 for fly, 0 for sitl) [-].
    pub link_id: Option<u8>,
    /// Accept unsigned frames while signing ours (default false: with a key, unsigned
    /// frames are rejected, except RADIO_STATUS as the spec allows) [-].
    pub accept_unsigned: bool,
}

impl SigningSettings {
    /// Check the fields; `prefix` is the TOML section name.
    pub fn validate(&self, prefix: &str) -> Result<(), crate::validate::ConfigError> {
        if let Some(p) = &self.key_file {
            if p.as_os_str().is_empty() {
                return Err(crate::validate::ConfigError::new(
                    format!("{prefix}.key_file"),
                    "\"\"",
                    "must be a path to a file of 64 hex digits",
                ));
            }
        }
        Ok(())
    }
}

/// Where the key comes from, in order of precedence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KeySource {
    /// `--signing-key-file PATH`.
    CommandLineFile(std::path::PathBuf),
    /// Environment variable [`KEY_ENV_VAR`].
    Environment,
    /// `[signing] key_file`.
    ConfigFile(std::path::PathBuf),
}

/// The signing configuration of one process, from the command line (`key_file`,
/// `link_id`, `accept_unsigned`), the environment ([`KEY_ENV_VAR`]) and the `[signing]`
/// section, in that order of precedence; `default_link_id` is the subcommand's default.
/// Returns `None` without a key; warnings (a key file readable by others) are returned for
/// the caller to log. Errors name the source of a bad key, and refuse signing options that
/// would do nothing without a key.
pub fn resolve(
    key_file: Option<&std::path::Path>,
    link_id: Option<u8>,
    accept_unsigned: bool,
    section: &SigningSettings,
    default_link_id: u8,
) -> Result<(Option<SigningConfig>, Vec<String>), String> {
    let mut warnings = Vec::new();
    let source = match (key_file, std::env::var_os(KEY_ENV_VAR), &section.key_file) {
        (Some(p), _, _) => Some(KeySource::CommandLineFile(p.to_path_buf())),
        (None, Some(_), _) => Some(KeySource::Environment),
        (None, None, Some(p)) => Some(KeySource::ConfigFile(p.clone())),
        (None, None, None) => None,
    };
    let key = match &source {
        None => None,
        Some(KeySource::CommandLineFile(p)) | Some(KeySource::ConfigFile(p)) => {
            let k = SigningKey::from_file(p)?;
            warnings.extend(key_file_permission_warning(p));
            Some(k)
        }
        Some(KeySource::Environment) => SigningKey::from_env(KEY_ENV_VAR)?,
    };
    let Some(key) = key else {
        if link_id.is_some() {
            return Err(format!(
                "--signing-link-id needs a signing key (--signing-key-file, {KEY_ENV_VAR} or [signing] key_file)"
            ));
        }
        if accept_unsigned {
            return Err(format!(
                "--accept-unsigned needs a signing key (--signing-key-file, {KEY_ENV_VAR} or [signing] key_file); without one every frame is accepted anyway"
            ));
        }
        return Ok((None, warnings));
    };
    Ok((
        Some(SigningConfig {
            key,
            link_id: link_id.or(section.link_id).unwrap_or(default_link_id),
            unsigned: if accept_unsigned || section.accept_unsigned {
                UnsignedPolicy::Accept
            } else {
                UnsignedPolicy::Reject
            },
        }),
        warnings,
    ))
}

/// What to do with unsigned frames when a key is set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnsignedPolicy {
    /// Reject every unsigned frame except RADIO_STATUS (the default, as the spec allows).
    Reject,
    /// Accept unsigned frames (signed ones must still verify).
    Accept,
}

/// Signing settings of a link.
#[derive(Debug, Clone)]
pub struct SigningConfig {
    /// Secret key.
    pub key: SigningKey,
    /// Link id stamped on our signed frames.
    pub link_id: u8,
    /// Unsigned-frame policy.
    pub unsigned: UnsignedPolicy,
}

/// Why a frame failed verification.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VerifyError {
    /// Unsigned and the policy rejects unsigned frames.
    Unsigned,
    /// Signature does not match the key.
    BadSignature,
    /// Timestamp not newer than the stream's last, or a new stream too far in the past.
    Replay,
}

/// Signing state of one link: our timestamp and the streams we have seen.
#[derive(Debug)]
pub struct Signer {
    config: SigningConfig,
    last_tx: u64,
    newest_seen: u64,
    streams: HashMap<(u8, u8, u8), u64>,
}

/// Now in signing units (10 µs since 2015-01-01).
pub fn signing_timestamp_now() -> u64 {
    let us = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);
    (us / 10).saturating_sub(SIGNING_EPOCH_UNIX_S * 100_000)
}

impl Signer {
    /// New state for `config`.
    pub fn new(config: SigningConfig) -> Self {
        Signer {
            config,
            last_tx: 0,
            newest_seen: 0,
            streams: HashMap::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SigningConfig {
        &self.config
    }

    /// Turn an unsigned MAVLink 2 frame (as from `frame::encode_v2`) into a signed one: set
    /// the flag, recompute the CRC, append link id, timestamp and signature. Returns `None`
    /// when `unsigned` is not a MAVLink 2 frame.
    pub fn sign(&mut self, unsigned: &[u8]) -> Option<Vec<u8>> {
        let f = frame::parse_frame(unsigned).ok()?;
        if f.version != mavlink::MavlinkVersion::V2 || f.signed {
            return None;
        }
        // Never behind the newest verified timestamp we received either (as pymavlink
        // does), so a peer whose clock runs ahead of ours still accepts our new streams.
        let ts = signing_timestamp_now()
            .max(self.last_tx + 1)
            .max(self.newest_seen);
        self.last_tx = ts;
        let plen = f.payload.len();
        let mut out = f.bytes[..10 + plen].to_vec();
        out[2] |= frame::IFLAG_SIGNED;
        let crc = frame::crc16(&out[1..], mavlink_extra_crc(f.msgid));
        out.extend_from_slice(&crc.to_le_bytes());
        out.push(self.config.link_id);
        out.extend_from_slice(&ts.to_le_bytes()[..6]);
        out.extend_from_slice(&[0u8; 6]);
        let sig = signature_of(&self.config.key, &out);
        let n = out.len();
        out[n - 6..].copy_from_slice(&sig);
        Some(out)
    }

    /// Verify a received frame against the key, the unsigned policy and the timestamp rules.
    pub fn verify(&mut self, f: &RawFrame<'_>) -> Result<(), VerifyError> {
        if !f.signed {
            return match self.config.unsigned {
                UnsignedPolicy::Accept => Ok(()),
                UnsignedPolicy::Reject if f.msgid == RADIO_STATUS_ID => Ok(()),
                UnsignedPolicy::Reject => Err(VerifyError::Unsigned),
            };
        }
        let b = f.bytes;
        if b.len() < SIGNATURE_LEN + 12 {
            return Err(VerifyError::BadSignature);
        }
        let sig_start = b.len() - SIGNATURE_LEN;
        let link_id = b[sig_start];
        let mut tsb = [0u8; 8];
        tsb[..6].copy_from_slice(&b[sig_start + 1..sig_start + 7]);
        let ts = u64::from_le_bytes(tsb);
        if signature_of(&self.config.key, b) != b[b.len() - 6..] {
            return Err(VerifyError::BadSignature);
        }
        let key = (link_id, f.header.system_id as u8, f.header.component_id);
        let now = signing_timestamp_now().max(self.newest_seen);
        match self.streams.get(&key) {
            Some(&last) if ts <= last => return Err(VerifyError::Replay),
            None if ts + NEW_STREAM_MAX_LAG < now => return Err(VerifyError::Replay),
            _ => {}
        }
        self.streams.insert(key, ts);
        self.newest_seen = self.newest_seen.max(ts);
        Ok(())
    }
}

fn mavlink_extra_crc(msgid: u32) -> u8 {
    use mavlink::Message;
    super::MavMessage::extra_crc(msgid)
}

/// SHA-256/48 signature of a complete signed frame (its last 6 bytes are ignored).
fn signature_of(key: &SigningKey, frame_bytes: &[u8]) -> [u8; 6] {
    let mut raw = [0u8; mavlink::consts::MAX_FRAME_SIZE];
    let n = frame_bytes.len().min(raw.len());
    raw[..n].copy_from_slice(&frame_bytes[..n]);
    let msg = MAVLinkV2MessageRaw::from_bytes_unparsed(raw);
    let mut out = [0u8; 6];
    msg.calculate_signature(&key.0, &mut out);
    out
}
