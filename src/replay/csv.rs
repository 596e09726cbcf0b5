//! `slung replay --csv DIR`: one CSV per message name (`HEARTBEAT.csv`, ...), columns
//! `timestamp_us, sysid, compid, seq`, then the message's fields by name (from the dialect's
//! field names; arrays and enums as printed by the dialect, quoted when they hold commas).

use crate::link::tlog::TlogRecord;
use mavlink::Message;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Split `a: 1, b: [1, 2], c: X { d: 2 }` at top-level commas into (name, value) pairs.
fn fields(body: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut depth = 0i32;
    let mut in_str = false;
    let mut start = 0;
    let bytes = body.as_bytes();
    let mut push = |s: &str| {
        if let Some((k, v)) = s.split_once(':') {
            let v = v.trim();
            out.push((
                k.trim().to_string(),
                char_array(v).unwrap_or_else(|| v.to_string()),
            ));
        }
    };
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'"' => in_str = !in_str,
            b'\\' if in_str => i += 1,
            b'[' | b'{' | b'(' if !in_str => depth += 1,
            b']' | b'}' | b')' if !in_str => depth -= 1,
            b',' if !in_str && depth == 0 => {
                push(&body[start..i]);
                start = i + 1;
            }
            _ => {}
        }
        i += 1;
    }
    push(&body[start..]);
    out
}

/// `CharArray { data: [104, 105, 0], str_len: 2 }` (the dialect's char[] fields) as text.
fn char_array(v: &str) -> Option<String> {
    let rest = v.strip_prefix("CharArray {")?;
    let (a, b) = (rest.find('[')?, rest.find(']')?);
    let bytes: Vec<u8> = rest
        .get(a + 1..b)?
        .split(',')
        .filter_map(|x| x.trim().parse::<u8>().ok())
        .collect();
    let len: usize = rest
        .get(b..)?
        .split("str_len:")
        .nth(1)?
        .trim()
        .trim_end_matches('}')
        .trim()
        .parse()
        .ok()?;
    Some(String::from_utf8_lossy(bytes.get(..len.min(bytes.len()))?).into_owned())
}

/// The fields of a message, by name, in the dialect's order.
pub fn message_fields(msg: &crate::link::MavMessage) -> Vec<(String, String)> {
    let s = format!("{msg:?}");
    match (s.find('{'), s.rfind('}')) {
        (Some(a), Some(b)) if b > a => fields(&s[a + 1..b]),
        _ => Vec::new(),
    }
}

fn quote(v: &str) -> String {
    if v.contains(',') || v.contains('"') || v.contains('\n') {
        format!("\"{}\"", v.replace('"', "\"\""))
    } else {
        v.to_string()
    }
}

/// Write one CSV per message name into `dir` (created); returns the files written.
pub fn export(records: &[TlogRecord], dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let mut files: BTreeMap<&'static str, (std::io::BufWriter<std::fs::File>, usize)> =
        BTreeMap::new();
    let mut order: Vec<usize> = (0..records.len()).collect();
    order.sort_by_key(|&i| records[i].timestamp_us);
    for &i in &order {
        let r = &records[i];
        let name = r.msg.message_name();
        let f = message_fields(&r.msg);
        if !files.contains_key(name) {
            let mut w =
                std::io::BufWriter::new(std::fs::File::create(dir.join(format!("{name}.csv")))?);
            let head: Vec<String> = f.iter().map(|(k, _)| quote(k)).collect();
            writeln!(w, "timestamp_us,sysid,compid,seq,{}", head.join(","))?;
            files.insert(name, (w, f.len()));
        }
        let (w, n) = files.get_mut(name).expect("inserted");
        let vals: Vec<String> = f.iter().take(*n).map(|(_, v)| quote(v)).collect();
        writeln!(
            w,
            "{},{},{},{},{}",
            r.timestamp_us,
            r.header.system_id,
            r.header.component_id,
            r.header.sequence,
            vals.join(",")
        )?;
    }
    let mut out = Vec::new();
    for (name, (mut w, _)) in files {
        w.flush()?;
        out.push(dir.join(format!("{name}.csv")));
    }
    Ok(out)
}
