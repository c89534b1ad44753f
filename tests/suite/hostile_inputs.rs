//! Hostile inputs for the two loaders, `ddpkit::rbd::Model::from_urdf_str` (URDF) and
//! `ddpkit::problem_file::ProblemFile::{parse, load}` (TOML problem files): each input must
//! load or return an `Err` — never panic, never hang.
//!
//! Inputs: every prefix of the valid files (at a stride), wrong types, huge numbers
//! (±1e308, 1e400), NaN/inf, a 2000-link chain, cyclic link graphs, duplicate names, an empty
//! robot, non-UTF-8 bytes, non-regular files (a FIFO) as paths, and ≥ 5000 seeded random
//! mutations per loader (byte flips, deletions, insertions, duplicated/deleted/swapped lines,
//! replaced/swapped numbers). A panic becomes a test failure that prints the offending input
//! (`catch_unwind`); a hang is caught by a watchdog thread that prints the input it hung on.
//! Models that load are also run through `rnea`/`aba`/`crba` at `q = v = τ = 0`, which must
//! not panic either.

use ddpkit::problem_file::ProblemFile;
use ddpkit::rbd::{aba, crba, rnea, Model};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

const PANDA_URDF_PATH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/crates/ddpkit-rbd/models/panda_arm.urdf"
);
const PANDA_TOML_PATH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/examples/problems/panda_reach.toml"
);

/// Mutations per loader: a fixed number, so that a failure names a mutation that every run
/// reproduces (until session 23 the count depended on the machine's speed: at least 5000,
/// more for 2 s, and a slow machine failed under a 20 s cap).
const MUTATIONS: usize = 5000;
/// The watchdog of the mutation tests: a guard against a hang, far above their time.
const MUTATION_WATCHDOG: Duration = Duration::from_secs(300);

// ---------------------------------------------------------------------------------------
// Harness: catch panics, detect hangs
// ---------------------------------------------------------------------------------------

/// xorshift64* — deterministic, no crates.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn pick<'a, T>(&mut self, xs: &'a [T]) -> &'a T {
        &xs[self.below(xs.len())]
    }
}

/// What a loader did with one input.
#[derive(Debug, PartialEq, Eq, Clone, Copy)]
enum Outcome {
    Loaded,
    Rejected,
}

/// The input being processed, for the watchdog's report.
type Current = Arc<Mutex<String>>;

/// Runs `body` on a worker thread; fails the test (printing the input the worker was on) if
/// it does not finish within `limit`. The body returns a list of failures (panics), which are
/// reported together.
fn with_watchdog<F>(label: &str, limit: Duration, body: F)
where
    F: FnOnce(&Current) -> Vec<String> + Send + 'static,
{
    let current: Current = Arc::new(Mutex::new(String::new()));
    let (tx, rx) = mpsc::channel();
    let cur = current.clone();
    std::thread::Builder::new()
        .name(format!("{label}-worker"))
        .stack_size(64 << 20)
        .spawn(move || {
            let failures = body(&cur);
            let _ = tx.send(failures);
        })
        .unwrap();
    match rx.recv_timeout(limit) {
        Ok(failures) => {
            assert!(
                failures.is_empty(),
                "{label}: {} input(s) panicked; the first ones:\n\n{}",
                failures.len(),
                failures
                    .iter()
                    .take(5)
                    .cloned()
                    .collect::<Vec<_>>()
                    .join("\n\n----------------\n\n")
            );
        }
        Err(mpsc::RecvTimeoutError::Timeout) => {
            let input = current.lock().map(|s| s.clone()).unwrap_or_default();
            panic!(
                "{label}: no answer after {limit:?} (hang); the input being processed:\n{}",
                excerpt(&input)
            );
        }
        Err(mpsc::RecvTimeoutError::Disconnected) => {
            // The worker died without sending: a panic escaped catch_unwind's protection.
            let input = current.lock().map(|s| s.clone()).unwrap_or_default();
            panic!(
                "{label}: worker died; the input being processed:\n{}",
                excerpt(&input)
            );
        }
    }
}

fn excerpt(s: &str) -> String {
    const MAX: usize = 12_000;
    if s.len() <= MAX {
        s.to_string()
    } else {
        let mut end = MAX;
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        format!("{}\n… ({} bytes in all)", &s[..end], s.len())
    }
}

fn panic_message(e: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = e.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = e.downcast_ref::<String>() {
        s.clone()
    } else {
        "<non-string panic payload>".into()
    }
}

/// Loads a URDF string; on success also runs RNEA, ABA and CRBA at zero. `Err(message)` if
/// anything panicked.
fn try_urdf(what: &str, text: &str, current: &Current) -> Result<Outcome, String> {
    if let Ok(mut c) = current.lock() {
        c.clear();
        c.push_str(what);
        c.push('\n');
        c.push_str(text);
    }
    let r = catch_unwind(AssertUnwindSafe(|| match Model::from_urdf_str(text) {
        Ok(model) => {
            exercise(&model);
            Outcome::Loaded
        }
        Err(e) => {
            // Error messages must render, too.
            let _ = e.to_string();
            Outcome::Rejected
        }
    }));
    r.map_err(|e| {
        format!(
            "URDF input ({what}) panicked: {}\n--- input ---\n{}",
            panic_message(&*e),
            excerpt(text)
        )
    })
}

fn exercise(model: &Model) {
    let n = model.nv();
    let z = vec![0.0; n];
    let mut data = model.create_data::<f64>();
    let _ = rnea(model, &mut data, &z, &z, &z);
    let _ = aba(model, &mut data, &z, &z, &z);
    if n <= 200 {
        let _ = crba(model, &mut data, &z);
    }
}

fn try_toml(what: &str, text: &str, base: &Path, current: &Current) -> Result<Outcome, String> {
    if let Ok(mut c) = current.lock() {
        c.clear();
        c.push_str(what);
        c.push('\n');
        c.push_str(text);
    }
    let r = catch_unwind(AssertUnwindSafe(|| {
        match ProblemFile::parse(text, Path::new("hostile.toml"), base) {
            Ok(_) => Outcome::Loaded,
            Err(e) => {
                let _ = e.to_string();
                Outcome::Rejected
            }
        }
    }));
    r.map_err(|e| {
        format!(
            "TOML input ({what}) panicked: {}\n--- input ---\n{}",
            panic_message(&*e),
            excerpt(text)
        )
    })
}

fn try_toml_file(
    what: &str,
    bytes: &[u8],
    dir: &Path,
    current: &Current,
) -> Result<Outcome, String> {
    let path = dir.join("hostile_bytes.toml");
    std::fs::write(&path, bytes).unwrap();
    if let Ok(mut c) = current.lock() {
        c.clear();
        c.push_str(what);
        c.push('\n');
        c.push_str(&String::from_utf8_lossy(bytes));
    }
    let r = catch_unwind(AssertUnwindSafe(|| match ProblemFile::load(&path) {
        Ok(_) => Outcome::Loaded,
        Err(e) => {
            let _ = e.to_string();
            Outcome::Rejected
        }
    }));
    r.map_err(|e| {
        format!(
            "TOML file ({what}) panicked: {}\n--- input (lossy) ---\n{}",
            panic_message(&*e),
            excerpt(&String::from_utf8_lossy(bytes))
        )
    })
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ddpkit-hostile-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn panda_urdf() -> String {
    std::fs::read_to_string(PANDA_URDF_PATH).unwrap()
}

/// The example problem file with the URDF path made absolute (so any base directory works).
fn panda_toml() -> String {
    let text = std::fs::read_to_string(PANDA_TOML_PATH).unwrap();
    let out = text.replace(
        "urdf = \"../../crates/ddpkit-rbd/models/panda_arm.urdf\"",
        &format!("urdf = \"{PANDA_URDF_PATH}\""),
    );
    assert_ne!(
        out, text,
        "the example's urdf line changed; update the test"
    );
    out
}

/// Byte ranges of the numeric tokens of `s` (digits with sign, '.', exponent).
fn number_spans(s: &str) -> Vec<(usize, usize)> {
    let b = s.as_bytes();
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit()
            || ((b[i] == b'-' || b[i] == b'.') && i + 1 < b.len() && b[i + 1].is_ascii_digit());
        let prev_ok = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && prev_ok {
            let start = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_digit()
                    || b[i] == b'.'
                    || b[i] == b'e'
                    || b[i] == b'E'
                    || ((b[i] == b'-' || b[i] == b'+') && (b[i - 1] == b'e' || b[i - 1] == b'E')))
            {
                i += 1;
            }
            spans.push((start, i));
        } else {
            i += 1;
        }
    }
    spans
}

const HOSTILE_NUMBERS: &[&str] = &[
    "1e308",
    "-1e308",
    "1e400",
    "-1e400",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "+inf",
    "0",
    "-0",
    "1e-320",
    "-1",
    "18446744073709551616",
    "9223372036854775807",
    "1.7976931348623157e308",
    "4.9e-324",
    "",
    "1e",
    "--1",
    "0x10",
    "1_000",
];

const SNIPPETS: &[&str] = &[
    "<", ">", "</", "/>", "\"", "'", "=", " ", "\n", "[", "]", "[[", "]]", ",", "{", "}", "#",
    "1e308", "-1e308", "1e400", "NaN", "nan", "inf", "-inf", "0", "-", ".", "e", "\\", "\\u",
    "é", "€", "😀", "\u{0}", "\u{feff}", "&amp;", "&#0;", "&#xD800;", "&unknown;", "]]>",
    "<!--", "-->", "<![CDATA[", "<?xml version=\"1.0\"?>", "<!DOCTYPE r [<!ENTITY a \"aaaa\">]>",
    "<link name=\"panda_link1\"/>", "<link name=\"extra\"/>",
    "<joint name=\"x\" type=\"fixed\"><parent link=\"panda_link7\"/><child link=\"panda_link0\"/></joint>",
    "<joint name=\"y\" type=\"revolute\"><parent link=\"panda_link3\"/><child link=\"panda_link3\"/></joint>",
    "type=\"floating\"", "type=\"planar\"", "type=\"spherical\"", "\n[task]\n", "\n[robot]\n",
    "horizon = 0\n", "dt = -1\n", "q0 = []\n", "= \"\"", "= [1e308, 1e400]", "'''", "\"\"\"",
];

/// One random edit of `bytes`.
fn mutate_once(rng: &mut Rng, bytes: &mut Vec<u8>) {
    let len = bytes.len();
    match rng.below(9) {
        // Byte flip (random or structural byte).
        0 => {
            if len > 0 {
                let i = rng.below(len);
                bytes[i] = if rng.below(2) == 0 {
                    rng.next() as u8
                } else {
                    *rng.pick(b"<>\"'=/[]{},.-+e0123456789 \n\t#\\")
                };
            }
        }
        // Delete a range.
        1 => {
            if len > 0 {
                let i = rng.below(len);
                let n = 1 + rng.below(24.min(len - i));
                bytes.drain(i..i + n);
            }
        }
        // Insert a snippet.
        2 | 3 => {
            let i = rng.below(len + 1);
            let s = rng.pick(SNIPPETS).as_bytes();
            bytes.splice(i..i, s.iter().copied());
        }
        // Duplicate, delete or swap lines.
        4 | 5 => {
            let text = String::from_utf8_lossy(bytes).into_owned();
            let mut lines: Vec<&str> = text.split('\n').collect();
            let nl = lines.len();
            let a = rng.below(nl);
            let b = rng.below(nl);
            match rng.below(3) {
                0 => {
                    let l = lines[a];
                    lines.insert(b, l);
                }
                1 => {
                    lines.remove(a);
                }
                _ => lines.swap(a, b),
            }
            *bytes = lines.join("\n").into_bytes();
        }
        // Replace a number with a hostile one, or swap two numbers.
        _ => {
            let text = String::from_utf8_lossy(bytes).into_owned();
            let spans = number_spans(&text);
            if spans.is_empty() {
                return;
            }
            let (s, e) = *rng.pick(&spans);
            if rng.below(2) == 0 {
                let mut out = text[..s].to_string();
                let h: &&str = rng.pick(HOSTILE_NUMBERS);
                out.push_str(h);
                out.push_str(&text[e..]);
                *bytes = out.into_bytes();
            } else {
                let (s2, e2) = *rng.pick(&spans);
                if s2 == s {
                    return;
                }
                let (first, second) = if s < s2 {
                    ((s, e), (s2, e2))
                } else {
                    ((s2, e2), (s, e))
                };
                let mut out = text[..first.0].to_string();
                out.push_str(&text[second.0..second.1]);
                out.push_str(&text[first.1..second.0]);
                out.push_str(&text[first.0..first.1]);
                out.push_str(&text[second.1..]);
                *bytes = out.into_bytes();
            }
        }
    }
}

fn mutated(rng: &mut Rng, base: &str) -> Vec<u8> {
    let mut bytes = base.as_bytes().to_vec();
    for _ in 0..1 + rng.below(3) {
        mutate_once(rng, &mut bytes);
    }
    bytes
}

// ---------------------------------------------------------------------------------------
// URDF
// ---------------------------------------------------------------------------------------

fn link(name: &str, mass: &str) -> String {
    format!(
        "<link name=\"{name}\"><inertial><mass value=\"{mass}\"/>\
         <inertia ixx=\"0.01\" ixy=\"0\" ixz=\"0\" iyy=\"0.01\" iyz=\"0\" izz=\"0.01\"/></inertial></link>\n"
    )
}

fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
    format!(
        "<joint name=\"{name}\" type=\"{kind}\"><origin xyz=\"0 0 0.1\" rpy=\"0 0 0\"/>\
         <parent link=\"{parent}\"/><child link=\"{child}\"/><axis xyz=\"0 0 1\"/>\
         <limit lower=\"-1\" upper=\"1\" effort=\"10\" velocity=\"1\"/></joint>\n"
    )
}

fn robot(body: &str) -> String {
    format!("<?xml version=\"1.0\"?>\n<robot name=\"hostile\">\n{body}</robot>\n")
}

/// Hand-written hostile URDFs and what the loader must say (`None`: either is fine).
fn urdf_cases() -> Vec<(String, String, Option<Outcome>)> {
    use Outcome::*;
    let mut v: Vec<(String, String, Option<Outcome>)> = Vec::new();
    let mut add = |what: &str, text: String, expect: Option<Outcome>| {
        v.push((what.to_string(), text, expect))
    };
    let chain = |n: usize| {
        let mut s = link("l0", "1");
        for i in 1..=n {
            s += &link(&format!("l{i}"), "1");
            s += &joint(
                &format!("j{i}"),
                "revolute",
                &format!("l{}", i - 1),
                &format!("l{i}"),
            );
        }
        robot(&s)
    };
    add("valid 3-link chain", chain(3), Some(Loaded));
    add("empty document", String::new(), Some(Rejected));
    add("empty robot", "<robot name=\"r\"/>".into(), Some(Rejected));
    add("empty robot (open/close)", robot(""), Some(Rejected));
    add("only whitespace", "   \n\t ".into(), Some(Rejected));
    add("not xml", "hello world".into(), Some(Rejected));
    add("single link, no joints", robot(&link("base", "1")), None);
    add(
        "single massless link",
        robot("<link name=\"base\"/>\n"),
        None,
    );
    // Cycles.
    add(
        "cycle l1→l2→l3→l1 beside a root",
        robot(&format!(
            "{}{}{}{}{}{}{}",
            link("root", "1"),
            link("l1", "1"),
            link("l2", "1"),
            link("l3", "1"),
            joint("a", "revolute", "l1", "l2"),
            joint("b", "revolute", "l2", "l3"),
            joint("c", "revolute", "l3", "l1"),
        )),
        Some(Rejected),
    );
    add(
        "cycle with no root",
        robot(&format!(
            "{}{}{}{}",
            link("l1", "1"),
            link("l2", "1"),
            joint("a", "revolute", "l1", "l2"),
            joint("b", "revolute", "l2", "l1"),
        )),
        Some(Rejected),
    );
    add(
        "self loop",
        robot(&format!(
            "{}{}{}",
            link("root", "1"),
            link("l1", "1"),
            joint("a", "revolute", "l1", "l1"),
        )),
        Some(Rejected),
    );
    add(
        "self loop on the root",
        robot(&format!(
            "{}{}",
            link("root", "1"),
            joint("a", "fixed", "root", "root")
        )),
        Some(Rejected),
    );
    add(
        "fixed-joint cycle",
        robot(&format!(
            "{}{}{}{}{}{}",
            link("root", "1"),
            link("l1", "1"),
            link("l2", "1"),
            joint("a", "revolute", "root", "l1"),
            joint("b", "fixed", "l1", "l2"),
            joint("c", "fixed", "l2", "l1"),
        )),
        Some(Rejected),
    );
    // Duplicates and dangling references.
    add(
        "duplicate link",
        robot(&format!("{}{}", link("a", "1"), link("a", "1"))),
        Some(Rejected),
    );
    add(
        "duplicate joint",
        robot(&format!(
            "{}{}{}{}{}",
            link("r", "1"),
            link("a", "1"),
            link("b", "1"),
            joint("j", "revolute", "r", "a"),
            joint("j", "revolute", "r", "b"),
        )),
        Some(Rejected),
    );
    add(
        "two parents",
        robot(&format!(
            "{}{}{}{}{}",
            link("r", "1"),
            link("a", "1"),
            link("b", "1"),
            joint("j1", "revolute", "r", "b"),
            joint("j2", "revolute", "a", "b"),
        )),
        Some(Rejected),
    );
    add(
        "unknown link",
        robot(&format!(
            "{}{}",
            link("r", "1"),
            joint("j", "revolute", "r", "ghost")
        )),
        Some(Rejected),
    );
    add(
        "two roots",
        robot(&format!("{}{}", link("r1", "1"), link("r2", "1"))),
        Some(Rejected),
    );
    add(
        "empty names",
        robot(&format!(
            "{}{}{}",
            link("", "1"),
            link("a", "1"),
            joint("", "revolute", "", "a")
        )),
        None,
    );
    // Wrong types and unsupported joints.
    for kind in ["floating", "planar", "spherical", "ball", "", "REVOLUTE"] {
        add(
            &format!("joint type '{kind}'"),
            robot(&format!(
                "{}{}{}",
                link("r", "1"),
                link("a", "1"),
                joint("j", kind, "r", "a")
            )),
            Some(Rejected),
        );
    }
    for mass in [
        "abc", "", "1 2", "1e400", "-1e400", "NaN", "inf", "-1", "-0", "0", "1e308", "1e-320",
    ] {
        add(
            &format!("mass '{mass}'"),
            robot(&format!(
                "{}{}{}",
                link("r", "1"),
                link("a", mass),
                joint("j", "revolute", "r", "a")
            )),
            if matches!(mass, "1e308" | "1e-320" | "-0" | "0") {
                None
            } else {
                Some(Rejected)
            },
        );
    }
    for (field, value) in [
        ("xyz", "1 2"),
        ("xyz", "1 2 3 4"),
        ("xyz", "a b c"),
        ("xyz", "1e400 0 0"),
        ("xyz", "NaN 0 0"),
        ("xyz", "1e308 1e308 1e308"),
        ("xyz", "-1e308 1e308 -1e308"),
        ("rpy", "1e308 1e308 1e308"),
        ("rpy", "inf 0 0"),
        ("rpy", "1e18 -1e18 1e18"),
    ] {
        let j = joint("j", "revolute", "r", "a").replace(
            if field == "xyz" {
                "xyz=\"0 0 0.1\""
            } else {
                "rpy=\"0 0 0\""
            },
            &format!("{field}=\"{value}\""),
        );
        add(
            &format!("joint origin {field}='{value}'"),
            robot(&format!("{}{}{}", link("r", "1"), link("a", "1"), j)),
            None,
        );
    }
    // A zero or tiny (below 1e-12) axis is refused, a huge finite one normalised (session
    // 24: its squared norm overflowed and the joint moved nothing), a non-finite one refused.
    for (axis, expect) in [
        ("0 0 0", Rejected),
        ("1e-300 0 0", Rejected),
        ("1e308 1e308 1e308", Loaded),
        ("1e400 0 0", Rejected),
        ("NaN 0 1", Rejected),
        ("1 0", Rejected),
        ("x y z", Rejected),
        ("1e-200 1e-200 1e-200", Rejected),
    ] {
        let j = joint("j", "revolute", "r", "a")
            .replace("<axis xyz=\"0 0 1\"/>", &format!("<axis xyz=\"{axis}\"/>"));
        add(
            &format!("axis '{axis}'"),
            robot(&format!("{}{}{}", link("r", "1"), link("a", "1"), j)),
            Some(expect),
        );
    }
    for (limit, expect) in [
        (
            "lower=\"NaN\" upper=\"1\" effort=\"1\" velocity=\"1\"",
            Some(Rejected),
        ),
        // Reversed (1e400 reads as +inf), and negative velocity and effort: rejected
        // (`RbdError::InvalidJointLimit`).
        (
            "lower=\"1e400\" upper=\"-1e400\" effort=\"1\" velocity=\"1\"",
            Some(Rejected),
        ),
        (
            "lower=\"1\" upper=\"-1\" effort=\"-1\" velocity=\"-1\"",
            Some(Rejected),
        ),
        (
            "lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"-1e-300\"",
            Some(Rejected),
        ),
        ("lower=\"x\"", None),
        ("", None),
    ] {
        let j = joint("j", "revolute", "r", "a").replace(
            "lower=\"-1\" upper=\"1\" effort=\"10\" velocity=\"1\"",
            limit,
        );
        add(
            &format!("limit '{limit}'"),
            robot(&format!("{}{}{}", link("r", "1"), link("a", "1"), j)),
            expect,
        );
    }
    for inertia in [
        "ixx=\"1e308\" ixy=\"1e308\" ixz=\"1e308\" iyy=\"1e308\" iyz=\"1e308\" izz=\"1e308\"",
        "ixx=\"1e308\" ixy=\"0\" ixz=\"0\" iyy=\"1e308\" iyz=\"0\" izz=\"1e308\"",
        "ixx=\"-1e308\" ixy=\"0\" ixz=\"0\" iyy=\"1e308\" iyz=\"0\" izz=\"1e308\"",
        "ixx=\"1e-320\" ixy=\"0\" ixz=\"0\" iyy=\"1e-320\" iyz=\"0\" izz=\"1e-320\"",
        "ixx=\"NaN\" ixy=\"0\" ixz=\"0\" iyy=\"1\" iyz=\"0\" izz=\"1\"",
        "ixx=\"1e400\" ixy=\"0\" ixz=\"0\" iyy=\"1\" iyz=\"0\" izz=\"1\"",
        "ixx=\"1\" ixy=\"2\" ixz=\"3\" iyy=\"1\" iyz=\"0\" izz=\"1\"",
        "ixx=\"10\" ixy=\"0\" ixz=\"0\" iyy=\"1\" iyz=\"0\" izz=\"1\"",
        "ixx=\"0\" ixy=\"0\" ixz=\"0\" iyy=\"0\" iyz=\"0\" izz=\"0\"",
        "ixx=\"1\"",
    ] {
        let l = link("a", "1").replace(
            "ixx=\"0.01\" ixy=\"0\" ixz=\"0\" iyy=\"0.01\" iyz=\"0\" izz=\"0.01\"",
            inertia,
        );
        add(
            &format!("inertia '{inertia}'"),
            robot(&format!(
                "{}{}{}",
                link("r", "1"),
                l,
                joint("j", "revolute", "r", "a")
            )),
            None,
        );
    }
    add(
        "massive fixed children overflowing the merged mass",
        robot(&format!(
            "{}{}{}{}{}{}",
            link("r", "1"),
            link("a", "1e308"),
            link("b", "1e308"),
            joint("j", "revolute", "r", "a"),
            joint("f", "fixed", "a", "b").replace("xyz=\"0 0 0.1\"", "xyz=\"1e300 0 0\""),
            "",
        )),
        None,
    );
    add(
        "deep nesting",
        format!(
            "<robot name=\"r\">{}{}</robot>",
            "<link name=\"a\">".repeat(5000),
            "</link>".repeat(5000)
        ),
        None,
    );
    add(
        "entity expansion",
        format!(
            "<?xml version=\"1.0\"?><!DOCTYPE robot [<!ENTITY a \"{}\">]><robot name=\"&a;&a;&a;\">{}</robot>",
            "x".repeat(1000),
            link("r", "1")
        ),
        None,
    );
    v
}

#[test]
fn urdf_hand_written_hostile_inputs() {
    with_watchdog("urdf hand-written", Duration::from_secs(30), |cur| {
        let mut failures = Vec::new();
        for (what, text, expect) in urdf_cases() {
            match try_urdf(&what, &text, cur) {
                Ok(got) => {
                    if let Some(e) = expect {
                        if got != e {
                            failures.push(format!("{what}: expected {e:?}, got {got:?}\n{text}"));
                        }
                    }
                }
                Err(p) => failures.push(p),
            }
        }
        failures
    });
}

#[test]
fn urdf_every_prefix_and_hostile_numbers() {
    with_watchdog("urdf prefixes/numbers", Duration::from_secs(40), |cur| {
        let text = panda_urdf();
        let mut failures = Vec::new();
        assert_eq!(try_urdf("valid", &text, cur), Ok(Outcome::Loaded));
        // Every prefix at stride 3 (plus the last few bytes one by one).
        let mut cuts: Vec<usize> = (0..text.len()).step_by(3).collect();
        cuts.extend(text.len().saturating_sub(16)..text.len());
        for cut in cuts {
            if !text.is_char_boundary(cut) {
                continue;
            }
            if let Err(p) = try_urdf(&format!("prefix of {cut} bytes"), &text[..cut], cur) {
                failures.push(p);
            }
        }
        // Every number replaced by each hostile number.
        for (s, e) in number_spans(&text) {
            for h in HOSTILE_NUMBERS {
                let t = format!("{}{}{}", &text[..s], h, &text[e..]);
                if let Err(p) = try_urdf(&format!("number at {s} replaced by '{h}'"), &t, cur) {
                    failures.push(p);
                }
            }
        }
        failures
    });
}

#[test]
fn urdf_2000_link_chain_loads_quickly() {
    with_watchdog("urdf deep chain", Duration::from_secs(20), |cur| {
        let n = 2000;
        let mut s = link("l0", "1");
        for i in 1..=n {
            s += &link(&format!("l{i}"), "0.5");
            let kind = if i % 2 == 0 { "revolute" } else { "fixed" };
            s += &joint(
                &format!("j{i}"),
                kind,
                &format!("l{}", i - 1),
                &format!("l{i}"),
            );
        }
        let text = robot(&s);
        let t = Instant::now();
        let mut failures = Vec::new();
        match try_urdf("2000-link chain", &text, cur) {
            Ok(Outcome::Loaded) => {
                let model = Model::from_urdf_str(&text).unwrap();
                assert_eq!(model.nv(), n / 2);
                assert_eq!(model.frames().len(), n + 1);
            }
            Ok(Outcome::Rejected) => failures.push("the valid 2000-link chain was refused".into()),
            Err(p) => failures.push(p),
        }
        // All movable: 2000 bodies.
        let mut s = link("l0", "1");
        for i in 1..=n {
            s += &link(&format!("l{i}"), "0.5");
            s += &joint(
                &format!("j{i}"),
                "continuous",
                &format!("l{}", i - 1),
                &format!("l{i}"),
            );
        }
        match try_urdf("2000 movable joints", &robot(&s), cur) {
            Ok(Outcome::Loaded) => {}
            Ok(Outcome::Rejected) => failures.push("the valid 2000-joint chain was refused".into()),
            Err(p) => failures.push(p),
        }
        // Their time is reported, not asserted (the watchdog guards against a hang; a load
        // quadratic in the links would show here and in the benchmarks).
        eprintln!(
            "2000-link URDFs loaded in {:.2} s",
            t.elapsed().as_secs_f64()
        );
        failures
    });
}

#[test]
fn urdf_non_utf8_and_non_regular_files() {
    let dir = temp_dir("urdf-files");
    let mut bytes = panda_urdf().into_bytes();
    bytes.splice(100..100, [0xff, 0xfe, 0xc3]);
    let bad = dir.join("bad.urdf");
    std::fs::write(&bad, &bytes).unwrap();
    assert!(Model::from_urdf_file(&bad).is_err());
    assert!(Model::from_urdf_file(dir.join("missing.urdf")).is_err());
    assert!(
        Model::from_urdf_file(&dir).is_err(),
        "a directory is not a URDF"
    );
    // A FIFO with no writer: opening it blocks forever unless the loader refuses
    // non-regular files first.
    let fifo = dir.join("fifo.urdf");
    let _ = std::fs::remove_file(&fifo);
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    // The FIFO case must run: a machine without mkfifo fails here rather than skip it.
    assert!(
        made.as_ref().is_ok_and(|s| s.success()),
        "mkfifo {}: {made:?}",
        fifo.display()
    );
    {
        let f = fifo.clone();
        with_watchdog("urdf fifo", Duration::from_secs(5), move |cur| {
            *cur.lock().unwrap() = format!("Model::from_urdf_file({})", f.display());
            assert!(Model::from_urdf_file(&f).is_err());
            Vec::new()
        });
    }
}

#[test]
fn urdf_random_mutations() {
    with_watchdog("urdf mutations", MUTATION_WATCHDOG, |cur| {
        let text = panda_urdf();
        let dir = temp_dir("urdf-mut");
        let mut rng = Rng::new(0x5eed_0001_d00d_f00d);
        let mut failures = Vec::new();
        let (mut loaded, mut rejected, mut n) = (0usize, 0usize, 0usize);
        let start = Instant::now();
        while n < MUTATIONS {
            let bytes = mutated(&mut rng, &text);
            n += 1;
            match String::from_utf8(bytes) {
                Ok(s) => match try_urdf(&format!("mutation #{n}"), &s, cur) {
                    Ok(Outcome::Loaded) => loaded += 1,
                    Ok(Outcome::Rejected) => rejected += 1,
                    Err(p) => failures.push(p),
                },
                Err(e) => {
                    // Not UTF-8: through a file.
                    let path = dir.join("m.urdf");
                    std::fs::write(&path, e.as_bytes()).unwrap();
                    let r = catch_unwind(|| Model::from_urdf_file(&path).is_ok());
                    match r {
                        Ok(true) => loaded += 1,
                        Ok(false) => rejected += 1,
                        Err(p) => failures.push(format!(
                            "non-UTF-8 URDF file panicked: {}\n{}",
                            panic_message(&*p),
                            String::from_utf8_lossy(e.as_bytes())
                        )),
                    }
                }
            }
        }
        // The mix must exercise both outcomes.
        assert!(
            loaded > 100 && rejected > 100,
            "loaded {loaded}, rejected {rejected}"
        );
        eprintln!(
            "{n} mutations in {:?}: {loaded} loaded, {rejected} rejected",
            start.elapsed()
        );
        failures
    });
}

// ---------------------------------------------------------------------------------------
// TOML problem files
// ---------------------------------------------------------------------------------------

#[test]
fn toml_every_prefix_and_hostile_values() {
    with_watchdog("toml prefixes/values", Duration::from_secs(40), |cur| {
        let text = panda_toml();
        let base = temp_dir("toml-base");
        let mut failures = Vec::new();
        assert_eq!(try_toml("valid", &text, &base, cur), Ok(Outcome::Loaded));
        for cut in 0..text.len() {
            if !text.is_char_boundary(cut) {
                continue;
            }
            if let Err(p) = try_toml(&format!("prefix of {cut} bytes"), &text[..cut], &base, cur) {
                failures.push(p);
            }
        }
        for (s, e) in number_spans(&text) {
            for h in HOSTILE_NUMBERS {
                let t = format!("{}{}{}", &text[..s], h, &text[e..]);
                if let Err(p) =
                    try_toml(&format!("number at {s} replaced by '{h}'"), &t, &base, cur)
                {
                    failures.push(p);
                }
            }
        }
        // Wrong types / hostile values, field by field.
        let replacements: &[(&str, &[&str])] = &[
            (
                "horizon = 100",
                &[
                    "horizon = \"100\"",
                    "horizon = -1",
                    "horizon = 1.5",
                    "horizon = 0",
                    "horizon = 18446744073709551616",
                    "horizon = 1e308",
                    "horizon = nan",
                    "horizon = [100]",
                    "horizon = {}",
                    "horizon = true",
                ],
            ),
            (
                "dt = 0.01",
                &[
                    "dt = \"0.01\"",
                    "dt = 0",
                    "dt = -0.01",
                    "dt = nan",
                    "dt = inf",
                    "dt = -inf",
                    "dt = 1e308",
                    "dt = 5e-324",
                    "dt = 1e400",
                    "dt = []",
                ],
            ),
            (
                "target = [0.45, 0.3, 0.35]",
                &[
                    "target = []",
                    "target = [1e308, 1e308, 1e308]",
                    "target = [nan, 0, 0]",
                    "target = [inf, 0, 0]",
                    "target = [1, 2]",
                    "target = [1, 2, 3, 4]",
                    "target = \"up\"",
                    "target = [\"a\", 0, 0]",
                    "target = [[1], 0, 0]",
                    "target = [-1e308, 1e308, -1e308]",
                ],
            ),
            (
                "q0 = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]",
                &[
                    "q0 = []",
                    "q0 = [1e308, 1e308, 1e308, 1e308, 1e308, 1e308, 1e308]",
                    "q0 = [nan, 0, 0, 0, 0, 0, 0]",
                    "q0 = [0, 0, 0, 0, 0, 0]",
                    "q0 = 0",
                    "q0 = [inf, -inf, 0, 0, 0, 0, 0]",
                    "q0 = [0, 0, 0, 0, 0, 0, 0, 0]",
                ],
            ),
            (
                "integrator = \"semi-implicit-euler\"",
                &[
                    "integrator = \"\"",
                    "integrator = \"rk5\"",
                    "integrator = 4",
                    "integrator = \"SEMI_IMPLICIT_EULER\"",
                    "integrator = \"é😀\"",
                ],
            ),
            (
                "guess = \"gravity\"",
                &["guess = \"\"", "guess = 1", "guess = \"GRAVITY\""],
            ),
            (
                "goal = 1.0",
                &[
                    "goal = -1",
                    "goal = nan",
                    "goal = inf",
                    "goal = 1e308",
                    "goal = \"x\"",
                ],
            ),
            (
                "terminal = 1000.0",
                &["terminal = 1e308", "terminal = -0.0", "terminal = -inf"],
            ),
            (
                "solvers = [\"ilqr\", \"ddp\"]",
                &[
                    "solvers = []",
                    "solvers = \"ilqr\"",
                    "solvers = [\"ilqr\", 3]",
                    "solvers = [\"sqp\"]",
                    "solvers = [\"\"]",
                ],
            ),
            (
                "max_iterations = 500",
                &[
                    "max_iterations = 0",
                    "max_iterations = -5",
                    "max_iterations = 1e10",
                    "max_iterations = 18446744073709551615",
                    "max_iterations = \"many\"",
                ],
            ),
            (
                "frame = \"panda_hand_tcp\"",
                &[
                    "frame = \"\"",
                    "frame = \"nope\"",
                    "frame = 7",
                    "frame = \"panda_link0\"",
                ],
            ),
            (
                "scale_running_by_dt = true",
                &["scale_running_by_dt = 1", "scale_running_by_dt = \"yes\""],
            ),
        ];
        for (from, tos) in replacements {
            assert!(text.contains(from), "example lost '{from}'");
            for to in *tos {
                let t = text.replacen(from, to, 1);
                if let Err(p) = try_toml(&format!("'{from}' → '{to}'"), &t, &base, cur) {
                    failures.push(p);
                }
            }
        }
        // Hostile URDF paths (regular files and directories only; non-regular files in
        // `toml_non_utf8_and_non_regular_files`).
        let urdf_line = format!("urdf = \"{PANDA_URDF_PATH}\"");
        for path in [
            "",
            "/",
            ".",
            "..",
            "missing.urdf",
            "/nonexistent/x.urdf",
            "\\u0000",
            "a\\u0000b",
            PANDA_TOML_PATH,
        ] {
            let t = text.replacen(&urdf_line, &format!("urdf = \"{path}\""), 1);
            if let Err(p) = try_toml(&format!("urdf path '{path}'"), &t, &base, cur) {
                failures.push(p);
            }
        }
        // Duplicate tables and keys, empty and odd documents.
        for t in [
            String::new(),
            "[robot]".to_string(),
            format!("{text}\n[robot]\nurdf = \"x\"\n"),
            format!("{text}\nhorizon = 5\n"),
            text.replace("[task]", "[task]\nhorizon = 7"),
            text.replace("[weights]", "[[weights]]"),
            text.replace("[solver]", "[solver]\nunknown_key = 1"),
            format!("{text}\n[extra]\n"),
            "robot = 1\ninitial = 2\ntask = 3\nweights = 4\n".to_string(),
            "\u{feff}".to_string() + &text,
            text.replace('\n', "\r\n"),
            text.replace('\n', "\r"),
        ] {
            if let Err(p) = try_toml("structural variant", &t, &base, cur) {
                failures.push(p);
            }
        }
        failures
    });
}

#[test]
fn toml_non_utf8_and_non_regular_files() {
    let dir = temp_dir("toml-files");
    let text = panda_toml();
    let cur: Current = Arc::new(Mutex::new(String::new()));
    let mut failures = Vec::new();
    for (i, insert) in [
        &[0xffu8][..],
        &[0xc3],
        &[0xe2, 0x82],
        &[0xf0, 0x9f, 0x98],
        &[0xed, 0xa0, 0x80],
        &[0x00],
    ]
    .iter()
    .enumerate()
    {
        for at in [0, 1, text.len() / 2, text.len()] {
            let mut b = text.clone().into_bytes();
            b.splice(at..at, insert.iter().copied());
            match try_toml_file(&format!("bytes #{i} at {at}"), &b, &dir, &cur) {
                Ok(Outcome::Loaded) => {
                    failures.push(format!("non-UTF-8/NUL bytes #{i} at {at} were accepted"))
                }
                Ok(Outcome::Rejected) => {}
                Err(p) => failures.push(p),
            }
        }
    }
    assert!(ProblemFile::load(dir.join("missing.toml")).is_err());
    assert!(
        ProblemFile::load(&dir).is_err(),
        "a directory is not a problem file"
    );
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));

    // FIFOs with no writer, as the problem file and as the URDF it names: opening one
    // blocks forever unless the loader refuses non-regular files first.
    let fifo = dir.join("fifo");
    let _ = std::fs::remove_file(&fifo);
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    // The FIFO cases must run: a machine without mkfifo fails here rather than skip them.
    assert!(
        made.as_ref().is_ok_and(|s| s.success()),
        "mkfifo {}: {made:?}",
        fifo.display()
    );
    {
        let f = fifo.clone();
        with_watchdog(
            "toml fifo as the problem file",
            Duration::from_secs(5),
            move |cur| {
                *cur.lock().unwrap() = format!("ProblemFile::load({})", f.display());
                assert!(ProblemFile::load(&f).is_err());
                Vec::new()
            },
        );
        let t = text.replacen(
            &format!("urdf = \"{PANDA_URDF_PATH}\""),
            &format!("urdf = \"{}\"", fifo.display()),
            1,
        );
        let d = dir.clone();
        with_watchdog(
            "toml naming a fifo as the urdf",
            Duration::from_secs(5),
            move |cur| match try_toml("urdf = fifo", &t, &d, cur) {
                Ok(Outcome::Rejected) => Vec::new(),
                Ok(Outcome::Loaded) => vec!["a FIFO was accepted as the URDF".into()],
                Err(p) => vec![p],
            },
        );
    }
}

#[test]
fn toml_random_mutations() {
    with_watchdog("toml mutations", MUTATION_WATCHDOG, |cur| {
        let text = panda_toml();
        let base = temp_dir("toml-mut");
        let mut rng = Rng::new(0x7061_5eed_0002_0002);
        let mut failures = Vec::new();
        let (mut loaded, mut rejected, mut n) = (0usize, 0usize, 0usize);
        let start = Instant::now();
        while n < MUTATIONS {
            let bytes = mutated(&mut rng, &text);
            n += 1;
            let what = format!("mutation #{n}");
            let r = match String::from_utf8(bytes) {
                Ok(s) => try_toml(&what, &s, &base, cur),
                Err(e) => try_toml_file(&what, e.as_bytes(), &base, cur),
            };
            match r {
                Ok(Outcome::Loaded) => loaded += 1,
                Ok(Outcome::Rejected) => rejected += 1,
                Err(p) => failures.push(p),
            }
        }
        assert!(
            loaded > 100 && rejected > 100,
            "loaded {loaded}, rejected {rejected}"
        );
        eprintln!(
            "{n} mutations in {:?}: {loaded} loaded, {rejected} rejected",
            start.elapsed()
        );
        failures
    });
}

/// Finite but huge inputs can overflow when bodies are merged (an infinite mass, a non-finite
/// parallel-axis term): the loader must reject such a model instead of loading one that makes
/// every algorithm return NaN. Both cases overflow, so both must be refused (until session 23
/// a load with finite parameters passed too).
#[test]
fn urdf_loaded_models_have_finite_parameters() {
    let cases = [
        (
            "two 1e308 kg links merged by a fixed joint",
            robot(&format!(
                "{}{}{}{}{}",
                link("r", "1"),
                link("a", "1e308"),
                link("b", "1e308"),
                joint("j", "revolute", "r", "a"),
                joint("f", "fixed", "a", "b"),
            )),
        ),
        (
            "a fixed child 1e200 m away (parallel-axis term overflows)",
            robot(&format!(
                "{}{}{}{}{}",
                link("r", "1"),
                link("a", "1"),
                link("b", "1"),
                joint("j", "revolute", "r", "a"),
                joint("f", "fixed", "a", "b").replace("xyz=\"0 0 0.1\"", "xyz=\"1e200 0 0\""),
            )),
        ),
    ];
    let mut bad = Vec::new();
    for (what, text) in cases {
        if let Ok(model) = Model::from_urdf_str(&text) {
            let finite = model.joints().iter().all(|j| {
                j.inertia.mass.is_finite()
                    && j.inertia.com.iter().all(|x| x.is_finite())
                    && j.inertia.inertia.iter().all(|x| x.is_finite())
            });
            let masses: Vec<f64> = model.joints().iter().map(|j| j.inertia.mass).collect();
            bad.push(format!(
                "{what}: loaded (finite body parameters: {finite}; masses {masses:?})"
            ));
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}
