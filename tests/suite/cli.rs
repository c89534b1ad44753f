//! The `ddpkit` binary: the harness's JSON on the built-in problems, problem files, and every
//! kind of bad input (exit code 2, one-line message naming the file and what is wrong).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ddpkit(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ddpkit"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the ddpkit binary runs")
}

fn json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("valid JSON on stdout")
}

fn solver<'a>(doc: &'a Value, name: &str) -> &'a Value {
    doc["solvers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("solver {name} missing"))
}

const PANDA_OPT: f64 = 10.5749640374;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn compare_pendulum_json() {
    let doc = json(&ddpkit(&["compare", "pendulum", "--json"]));
    assert_eq!(doc["problem"], "pendulum");
    for name in ["ilqr", "ddp", "ddp-exact"] {
        let s = solver(&doc, name);
        assert_eq!(s["converged"], true);
        assert_eq!(s["status"], "converged");
        assert!(rel(s["cost"].as_f64().unwrap(), 77.2491123213) <= 1e-9);
        assert_eq!(s["final_state"].as_array().unwrap().len(), 2);
        assert_eq!(
            s["log"].as_array().unwrap().len() as u64,
            s["iterations"].as_u64().unwrap()
        );
        assert!(s["solve_ms"].as_f64().unwrap() > 0.0);
    }
    assert!(solver(&doc, "ilqr")["iterations"].as_u64().unwrap() <= 10);
}

#[test]
fn compare_swingup_json() {
    let doc = json(&ddpkit(&["compare", "swingup", "--json"]));
    for name in ["ilqr", "ddp", "ddp-exact"] {
        let s = solver(&doc, name);
        assert_eq!(s["converged"], true, "{name}");
        assert!(
            rel(s["cost"].as_f64().unwrap(), 63.0261541366) <= 1e-9,
            "{name}"
        );
    }
    let it = |n| solver(&doc, n)["iterations"].as_u64().unwrap();
    assert!(
        it("ddp") < it("ilqr"),
        "ddp {} vs ilqr {}",
        it("ddp"),
        it("ilqr")
    );
}

#[test]
fn compare_panda_reach_json() {
    let doc = json(&ddpkit(&["compare", "panda-reach", "--json"]));
    for name in ["ilqr", "ddp", "ddp-exact"] {
        let s = solver(&doc, name);
        assert_eq!(s["converged"], true, "{name}");
        let j = s["cost"].as_f64().unwrap();
        assert!(rel(j, PANDA_OPT) <= 1e-10, "{name}: J = {j}");
        let ee: Vec<f64> = s["final_ee_position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        for (a, b) in ee.iter().zip([0.44956, 0.29926, 0.34905]) {
            assert!((a - b).abs() < 5e-6, "{name}: end effector {ee:?}");
        }
    }
    let it = |n| solver(&doc, n)["iterations"].as_u64().unwrap();
    assert!(it("ilqr") <= 20, "ilqr {}", it("ilqr"));
    assert!(it("ddp") <= 12, "ddp {}", it("ddp"));
}

#[test]
fn solve_problem_file_matches_builtin() {
    let out_path = std::env::temp_dir().join(format!("ddpkit-sol-{}.json", std::process::id()));
    let doc = json(&ddpkit(&[
        "solve",
        "examples/problems/panda_reach.toml",
        "--json",
        "--out",
        out_path.to_str().unwrap(),
    ]));
    let names: Vec<&str> = doc["solvers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["ilqr", "ddp"]);
    for name in ["ilqr", "ddp"] {
        let s = solver(&doc, name);
        assert_eq!(s["converged"], true);
        assert!(rel(s["cost"].as_f64().unwrap(), PANDA_OPT) <= 1e-10);
    }
    let sol: Value = serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
    let s0 = &sol["solutions"][0];
    assert_eq!(s0["xs"].as_array().unwrap().len(), 101);
    assert_eq!(s0["us"].as_array().unwrap().len(), 100);
    assert_eq!(s0["gains"][0].as_array().unwrap().len(), 7);
    assert_eq!(s0["gains"][0][0].as_array().unwrap().len(), 14);
    std::fs::remove_file(out_path).ok();
}

/// `panda-reach` with RK4 (`examples/problems/panda_reach_rk4.toml`): every solver converges
/// to the optimum that the reference derivatives (dual-number passes through the whole RK4
/// step, before RK4 had a structured path) reached at commit d126a4a: ilqr 10.642178151792846
/// in 25 iterations, ddp 10.642178151779664 in 13 (ddp-exact, 91 iterations, printed the same
/// ten digits), to 1e-12 (the stage-wise derivatives reach them within 1e-15), and in at most
/// a fifth more iterations. The optimum checks the Jacobians end to end; the contracted
/// Hessians, which change only the path to it (with the stage adjoint 1 % off, `ddp-exact`
/// still converged, in 82 iterations), are checked against the reference in
/// `arm_rk4_matches_reference` (ddpkit-rbd's structured_derivatives).
#[test]
fn rk4_problem_file_reaches_the_reference_optimum() {
    const ILQR_OPT: f64 = 10.642178151792846;
    const DDP_OPT: f64 = 10.642178151779664;
    let doc = json(&ddpkit(&[
        "solve",
        "examples/problems/panda_reach_rk4.toml",
        "--json",
    ]));
    for (name, opt, iterations) in [
        ("ilqr", ILQR_OPT, 25),
        ("ddp", DDP_OPT, 13),
        ("ddp-exact", DDP_OPT, 91),
    ] {
        let s = solver(&doc, name);
        assert_eq!(s["converged"], true, "{name}");
        let j = s["cost"].as_f64().unwrap();
        assert!(rel(j, opt) <= 1e-12, "{name}: J = {j}");
        let it = s["iterations"].as_u64().unwrap();
        assert!(
            it * 5 <= iterations * 6,
            "{name}: {it} iterations, {iterations} with the reference path"
        );
    }
}

/// Write a problem file next to the test fixtures and return its path.
fn write_problem(name: &str, text: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("problems");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn fixture(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

/// An example problem file's text, its URDF path made absolute (the tests write their files
/// elsewhere).
fn example_file(name: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/problems")
            .join(name),
    )
    .unwrap()
    .replace(
        "../../crates/ddpkit-rbd/models/panda_arm.urdf",
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("crates/ddpkit-rbd/models/panda_arm.urdf")
            .to_string_lossy(),
    )
}

fn panda_file() -> String {
    example_file("panda_reach.toml")
}

#[test]
fn another_arm_without_code_changes() {
    let text = format!(
        r#"
[robot]
urdf = "{}"
frame = "tcp"
[initial]
q0 = [0.0, 0.4, -0.8, 0.02]
[task]
target = [0.35, 0.2, 0.45]
horizon = 60
dt = 0.01
integrator = "semi-implicit-euler"
[weights]
goal = 1.0
state = 0.1
control = 0.1
terminal = 1000.0
[solver]
solvers = ["ilqr", "ddp"]
"#,
        fixture("three_link_arm.urdf")
    );
    let p = write_problem("other_arm.toml", &text);
    let doc = json(&ddpkit(&["solve", p.to_str().unwrap(), "--json"]));
    agreed_cost(&doc);
    assert_eq!(
        solver(&doc, "ilqr")["final_state"]
            .as_array()
            .unwrap()
            .len(),
        8
    );
}

/// Both solvers of a `solve --json` document converged, to the same cost (1e-9); that cost.
fn agreed_cost(doc: &Value) -> f64 {
    let (a, b) = (solver(doc, "ilqr"), solver(doc, "ddp"));
    assert_eq!(a["converged"], true);
    assert_eq!(b["converged"], true);
    let (ja, jb) = (a["cost"].as_f64().unwrap(), b["cost"].as_f64().unwrap());
    assert!(rel(ja, jb) <= 1e-9, "{ja} vs {jb}");
    ja
}

/// A URDF of a base and one 1 kg link `arm` joined by the joint `elbow`, whose opening tag
/// continues with `joint` (its type, then its child elements).
fn one_joint_urdf(name: &str, joint: &str) -> PathBuf {
    write_problem(
        name,
        &format!(
            r#"<robot name="r"><link name="base"/><link name="arm"><inertial><mass value="1"/>
        <origin xyz="0.2 0 0"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
        </inertial></link><joint name="elbow" {joint}<parent link="base"/>
        <child link="arm"/></joint></robot>"#
        ),
    )
}

/// A model too large for the solvers' derivative workspaces, a 2500-joint chain (26 GB with
/// one worker against the default 8 GiB; they grow with the square of the joint count), is
/// refused with exit code 2 before any of them is made: by `solve` (one worker) and by
/// `bench --threads 2` (two workers, whose message adds "fewer threads").
#[test]
fn a_model_too_large_for_its_derivative_workspaces_is_refused() {
    let n = 2500;
    let inertial = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;
    let mut urdf = format!(r#"<robot name="chain"><link name="l0">{inertial}</link>"#);
    for i in 1..=n {
        urdf += &format!(
            r#"<link name="l{i}">{inertial}</link><joint name="j{i}" type="continuous"><origin xyz="0 0 0.1"/><parent link="l{}"/><child link="l{i}"/><axis xyz="0 1 0"/></joint>"#,
            i - 1
        );
    }
    urdf += "</robot>";
    let urdf = write_problem("chain2500.urdf", &urdf);
    let q0 = format!("[{}]", vec!["0.1"; n].join(", "));
    let file = write_problem(
        "chain2500.toml",
        &format!(
            "[robot]\nurdf = \"{}\"\nframe = \"l{n}\"\nlimits = [{}]\n[initial]\nq0 = {q0}\n\
             [task]\ntarget = [0.1, 0.0, 0.1]\nhorizon = 20\ndt = 0.01\n[weights]\ngoal = 1.0\n\
             state = 0.1\ncontrol = 0.1\nterminal = 100.0\n",
            urdf.display(),
            vec!["50"; n].join(", ")
        ),
    );
    let file = file.to_str().unwrap();
    one_line(
        &ddpkit(&["solve", file]),
        &[
            "chain2500.toml: horizon N = 20 (nx = 5000, nu = 2500)",
            "of it not growing with N: derivative workspaces, 1 worker per solver",
            "max_workspace_bytes = 8589934592 (8192.0 MiB): expected a smaller model or a larger \
             max_workspace_bytes (its derivative workspaces alone exceed it)",
        ],
    );
    one_line(
        &ddpkit(&["bench", file, "--solver", "ilqr", "--threads", "2"]),
        &[
            "2 workers per solver",
            "expected a smaller model, fewer threads or a larger max_workspace_bytes",
        ],
    );
}

/// Extreme but finite inputs that the checks pass: `bench` whose full solve fails exits with
/// 1 (as `solve` does) and says so in its JSON (`converged`); `mpc` on a circle of radius
/// 1e308 m reports finite tracking errors (their squares overflowed to an RMS of inf) and
/// prints them in metres where millimetres would overflow, and since its window solves fail
/// (the cost overflows), it says so and exits with 1 (session 19; it exited with 0 before).
#[test]
fn extreme_finite_inputs_give_finite_reports_and_honest_exit_codes() {
    let failing_bench = |extra: &[&str]| {
        let mut args = vec![
            "bench",
            "pendulum",
            "--dt",
            "1e308",
            "--trials",
            "1",
            "--solve-trials",
            "1",
        ];
        args.extend_from_slice(extra);
        ddpkit(&args)
    };
    let bench = failing_bench(&[]);
    assert_eq!(bench.status.code(), Some(1));
    let text = String::from_utf8_lossy(&bench.stdout);
    assert!(text.contains("cost inf (numerical-failure)"), "{text}");
    let bench = failing_bench(&["--json"]);
    assert_eq!(bench.status.code(), Some(1));
    let v: Value = serde_json::from_slice(&bench.stdout).unwrap();
    assert_eq!(v["converged"], false);
    assert_eq!(v["status"], "numerical-failure");
    let ok = json(&ddpkit(&["bench", "pendulum", "--trials", "1", "--json"]));
    assert_eq!(ok["converged"], true);
    let mpc = example_file("panda_mpc.toml").replace("radius = 0.05", "radius = 1e308");
    let p = write_problem("mpc_huge_radius.toml", &mpc);
    let out_dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mpc_huge_radius");
    let args = |json: bool| {
        let mut a = vec![
            "mpc",
            p.to_str().unwrap(),
            "--duration",
            "0.05",
            "--out",
            out_dir.to_str().unwrap(),
        ];
        if json {
            a.push("--json");
        }
        ddpkit(&a)
    };
    let out = args(true);
    assert_eq!(out.status.code(), Some(1));
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rms = report["error_rms"].as_f64().unwrap();
    assert!(rms.is_finite() && rms > 0.99e308, "{rms}");
    let steps = report["steps"].as_u64().unwrap();
    assert_eq!(
        report["failed_solves"].as_u64(),
        Some(steps),
        "every window fails"
    );
    let out = args(false);
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("tracking error RMS 1.000e308 m"), "{text}");
    assert!(
        text.contains(&format!("{steps} of {steps} window solves ended in")),
        "{text}"
    );
    assert!(!text.contains("inf"), "{text}");
}

/// Error lines stay short whatever the input: a problem file whose `q0` is one 5 MB line with
/// a string at its end quotes 100 characters around the error's column, and a 3 MB target
/// name (an unknown frame, quoted whole by its error) is cut in the middle to about
/// `MAX_MESSAGE_CHARS`, keeping both ends of the message.
#[test]
fn error_lines_are_capped() {
    let panda = panda_file();
    let q0 = panda
        .lines()
        .find(|l| l.starts_with("q0 = "))
        .unwrap()
        .to_string();
    let long = format!("q0 = [{}\"x\"]", "0.1, ".repeat(1_000_000));
    let p = write_problem("long_line.toml", &panda.replace(&q0, &long));
    let out = ddpkit(&["solve", p.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{}", &err[..err.len().min(500)]);
    assert_eq!(err.trim_end().lines().count(), 1);
    assert!(err.len() < 400, "{} bytes: {}", err.len(), &err[..500]);
    assert!(
        err.contains("(`…0.1, 0.1,") && err.contains("\"x\"]`)"),
        "{err}"
    );
    let frame = panda.lines().find(|l| l.starts_with("frame = ")).unwrap();
    let huge = format!("frame = \"{}\"", "f".repeat(3_000_000));
    let p = write_problem("huge_frame.toml", &panda.replace(frame, &huge));
    let out = ddpkit(&["solve", p.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(err.trim_end().lines().count(), 1);
    let chars = err.trim_end().chars().count();
    assert!((2000..2100).contains(&chars), "{chars} characters");
    assert!(
        err.starts_with("error: ")
            && err.contains(" characters left out] … ")
            && err
                .trim_end()
                .ends_with("panda_hand_tcp, panda_leftfinger, panda_rightfinger"),
        "{err}"
    );
}

/// `--out` of the wrong kind is refused before the run: a file where `compare` and `mpc`
/// want a folder (also as an ancestor of the folder, or as compare's `DIR/<problem>`), a
/// folder where `solve` wants a file, or a file as that file's folder.
/// Nothing runs: stdout stays empty.
#[test]
fn out_paths_of_the_wrong_kind_are_refused_before_running() {
    let file = write_problem("out_is_a_file.json", "{}");
    let file = file.to_str().unwrap();
    let below = format!("{file}/plots");
    for args in [
        vec!["compare", "pendulum", "--out", file],
        vec!["mpc", "--duration", "0.05", "--out", file],
        vec!["mpc", "--duration", "0.05", "--out", &below],
    ] {
        let out = ddpkit(&args);
        one_line(
            &out,
            &[
                &format!("cannot write '{file}': is a file, not a folder"),
                "--out names the folder for the outputs",
            ],
        );
        assert!(out.stdout.is_empty(), "{args:?} ran");
    }
    // compare writes to DIR/<problem>/: a file there is refused too.
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("out_with_a_file");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("pendulum"), "").unwrap();
    let out = ddpkit(&["compare", "pendulum", "--out", dir.to_str().unwrap()]);
    one_line(&out, &["pendulum': is a file, not a folder"]);
    assert!(out.stdout.is_empty());
    let solve = |out_path: &str| {
        ddpkit(&[
            "solve",
            "examples/problems/panda_reach.toml",
            "--out",
            out_path,
        ])
    };
    let out = solve(env!("CARGO_TARGET_TMPDIR"));
    one_line(
        &out,
        &["is a folder: --out names the JSON file for the solution"],
    );
    assert!(out.stdout.is_empty());
    let out = solve(&format!("{file}/solution.json"));
    one_line(
        &out,
        &[&format!("cannot write '{file}': is a file, not a folder: --out '{file}/solution.json' would be inside it")],
    );
    assert!(out.stdout.is_empty());
}

/// A reaching problem on the arm of `urdf` (frame `arm`) from `q0`, with `weights_extra`
/// appended to its `[weights]` table.
fn one_joint_file(urdf: &Path, q0: &str, weights_extra: &str) -> String {
    format!(
        "[robot]\nurdf = \"{}\"\nframe = \"arm\"\n[initial]\nq0 = {q0}\n[task]\n\
         target = [0.1, 0.0, 0.1]\nhorizon = 20\ndt = 0.01\n[weights]\ngoal = 1.0\n\
         state = 0.1\ncontrol = 0.1\nterminal = 100.0\n{weights_extra}",
        urdf.display()
    )
}

/// The `about X MiB` figure of a workspace refusal (`ProblemError::WorkspaceTooLarge`).
fn about_mib(message: &str) -> f64 {
    let start = message.find("about ").expect("an 'about X MiB' figure") + "about ".len();
    let len = message[start..]
        .find(" MiB")
        .expect("an 'about X MiB' figure");
    message[start..start + len].parse().expect("a number")
}

/// The refusal `ddpkit solve FILE` is checked to print: the library's own
/// (`harness::compare_reach_with` on the loaded file), so that the CLI tests follow the
/// estimate instead of pinning its digits (tests/allocations.rs checks the estimate itself).
fn solve_refusal(file: &Path) -> String {
    let pf = ddpkit::problem_file::ProblemFile::load(file).unwrap();
    let solvers = pf.solvers.clone();
    match ddpkit::harness::compare_reach_with(
        "file",
        &pf.spec,
        &solvers,
        &pf.settings,
        pf.ddp,
        |_, _| {},
    ) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("not refused"),
    }
}

/// The refusal of `ddpkit bench` for `req`, from the library (`bench::run_request`).
fn bench_refusal(req: &ddpkit::bench::BenchRequest) -> String {
    match ddpkit::bench::run_request(req) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("not refused"),
    }
}

/// `about X MiB` with the library's figure, as the CLI prints it.
fn about(message: &str) -> String {
    format!("about {:.1} MiB", about_mib(message))
}

/// A bad-input exit: code 2, one line on stderr containing each of `needles`, no panic.
fn one_line(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    for n in needles {
        assert!(err.contains(n), "'{n}' not in: {err}");
    }
}

/// Run `solve` on a bad file: exit code 2, one line on stderr containing each of `needles`,
/// no panic.
fn assert_bad(name: &str, text: &str, needles: &[&str]) {
    let p = write_problem(name, text);
    let out = ddpkit(&["solve", p.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name}: {err}");
    assert!(!err.contains("panicked"), "{name}: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{name}: one line expected: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "{name}: '{n}' not in: {err}");
    }
}

#[test]
fn bad_problem_files_exit_2_with_a_clear_message() {
    let base = panda_file();
    // A time step printed as the settings are, not as 309 digits.
    assert_bad(
        "bad_dt.toml",
        &base.replacen("\ndt = 0.01", "\ndt = -1e308", 1),
        &["field 'task.dt': -1e308 is not a finite time step > 0"],
    );
    // Missing file.
    let out = ddpkit(&["solve", "does/not/exist.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("does/not/exist.toml"));
    // Malformed URDF.
    let bad_urdf = write_problem("bad.urdf", "<robot name='x'><link name='a'></robot");
    assert_bad(
        "malformed_urdf.toml",
        &base.replace(
            &base
                .lines()
                .find(|l| l.starts_with("urdf"))
                .unwrap()
                .to_string(),
            &format!("urdf = \"{}\"", bad_urdf.display()),
        ),
        &["bad.urdf"],
    );
    // Missing URDF file.
    assert_bad(
        "missing_urdf.toml",
        &base.replace("panda_arm.urdf", "no_such_arm.urdf"),
        &["no_such_arm.urdf"],
    );
    // Unknown frame.
    assert_bad(
        "unknown_frame.toml",
        &base.replace("\"panda_hand_tcp\"", "\"panda_nose\""),
        &["panda_nose"],
    );
    // Unsupported joint.
    let floating = write_problem(
        "floating.urdf",
        r#"<robot name="f"><link name="a"/><link name="b"><inertial><mass value="1"/>
        <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
        <joint name="free" type="floating"><parent link="a"/><child link="b"/></joint></robot>"#,
    );
    assert_bad(
        "floating.toml",
        &base
            .replace(
                &base
                    .lines()
                    .find(|l| l.starts_with("urdf"))
                    .unwrap()
                    .to_string(),
                &format!("urdf = \"{}\"", floating.display()),
            )
            .replace("\"panda_hand_tcp\"", "\"b\""),
        &["free", "floating"],
    );
    // Wrong-length q0.
    assert_bad(
        "short_q0.toml",
        &base.replace(
            "q0 = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]",
            "q0 = [0.0, -0.785398, 0.0]",
        ),
        &["short_q0.toml", "initial.q0", "expected 7"],
    );
    // Non-finite target.
    assert_bad(
        "nan_target.toml",
        &base.replace("target = [0.45, 0.3, 0.35]", "target = [0.45, nan, 0.35]"),
        &["nan_target.toml", "task.target", "not finite"],
    );
    // Not TOML, wrong type, unknown field: the TOML error with its position.
    assert_bad("garbage.toml", "[robot\nurdf = ", &["garbage.toml", "line"]);
    assert_bad(
        "wrong_type.toml",
        &base.replace("horizon = 100", "horizon = \"long\""),
        &["wrong_type.toml", "horizon"],
    );
    assert_bad(
        "typo.toml",
        &base.replace("terminal = 1000.0", "terminal = 1000.0\nterminl = 3.0"),
        &["typo.toml", "terminl"],
    );
    assert_bad(
        "bad_solver.toml",
        &base.replace("solvers = [\"ilqr\", \"ddp\"]", "solvers = [\"newton\"]"),
        &["bad_solver.toml", "newton"],
    );
    assert_bad(
        "neg_weight.toml",
        &base.replace("goal = 1.0", "goal = -1.0"),
        &["neg_weight.toml", "weights.goal"],
    );
    assert_bad(
        "neg_limits.toml",
        &base.replace(
            "terminal = 1000.0",
            "terminal = 1000.0\nposition_limits = -5.0",
        ),
        &["neg_limits.toml", "weights.position_limits", "-5"],
    );
    assert_bad(
        "nan_vlimits.toml",
        &base.replace(
            "terminal = 1000.0",
            "terminal = 1000.0\nvelocity_limits = nan",
        ),
        &["nan_vlimits.toml", "weights.velocity_limits", "NaN"],
    );
    // Solver settings out of range: `field 'solver.<name>'` (the first setting out of range)
    // and the setting's name and value.
    for (setting, needle) in [
        ("lambda_factor = 1.0", "lambda_factor = 1"),
        ("lambda_min = 0.0", "lambda_min = 0"),
        (
            "lambda_init = 1e12",
            "lambda_init = 1000000000000 (lambda_max = 10000000000)",
        ),
        (
            "lambda_max = nan",
            "lambda_max = NaN: expected a finite number",
        ),
        ("lambda_max = -1", "lambda_max = -1 (lambda_min = 0.000001)"),
        (
            "lambda_min = 1e308",
            "lambda_max = 10000000000 (lambda_min = 1e308)",
        ),
        ("line_search_steps = 61", "line_search_steps = 61"),
        ("armijo = 1.5", "armijo = 1.5"),
        ("threads = 0", "threads = 0"),
        ("threads = 100000", "threads = 100000"),
        ("max_workspace_bytes = 0", "max_workspace_bytes = 0"),
    ] {
        assert_bad(
            "bad_setting.toml",
            &base.replace(
                "max_iterations = 500",
                &format!("max_iterations = 500\n{setting}"),
            ),
            &[
                "bad_setting.toml",
                &format!("field 'solver.{}'", needle.split(" = ").next().unwrap()),
                needle,
            ],
        );
    }
    // One-joint arms (`one_joint_urdf`, `one_joint_file`): (name, the joint's type and
    // elements, q0, extra weights, what the message must say).
    let one_joint_cases: [(&str, &str, &str, &str, &[&str]); 3] = [
        // Limits reversed.
        (
            "reversed",
            r#"type="revolute"><axis xyz="0 1 0"/>
            <limit lower="1.2" upper="-1.2" effort="5" velocity="2"/>"#,
            "[0.0]",
            "",
            &[
                "field 'robot.urdf'",
                "'elbow'",
                "lower=\"1.2\"",
                "lower <= upper",
            ],
        ),
        // No movable joint (one fixed joint): nothing to control. Reported as the URDF's
        // problem even with a q0 of the usual length (it was `initial.q0: expected 0
        // values, got 1`).
        (
            "fixed_only",
            r#"type="fixed">"#,
            "[0.0]",
            "",
            &[
                "fixed_only.toml: field 'robot.urdf'",
                "no movable joint",
                "expected at least one revolute, continuous or prismatic joint",
            ],
        ),
        // A speed-limit penalty on a joint whose URDF velocity limit is 0: the velocity hint.
        (
            "still",
            r#"type="revolute"><axis xyz="0 1 0"/>
            <limit lower="-1" upper="1" effort="5" velocity="0"/>"#,
            "[0.0]",
            "velocity_limits = 10.0\n",
            &[
                "weights.velocity_limits",
                "velocity limits [0, 0]",
                "(the URDF's <limit velocity> is not > 0)",
            ],
        ),
    ];
    for (name, joint, q0, extra, needles) in one_joint_cases {
        let urdf = one_joint_urdf(&format!("{name}.urdf"), joint);
        let file = format!("{name}.toml");
        let mut all = vec![file.as_str()];
        all.extend_from_slice(needles);
        assert_bad(&file, &one_joint_file(&urdf, q0, extra), &all);
    }
    // `robot.limits` of another type, and an `[mpc]` centre of 4 entries.
    assert_bad(
        "limits_type.toml",
        &base.replace(
            "frame = \"panda_hand_tcp\"",
            "frame = \"panda_hand_tcp\"\nlimits = 3",
        ),
        &[
            "limits_type.toml",
            "\"urdf\" or an array of torque limits, one number per joint",
        ],
    );
    let mpc = example_file("panda_mpc.toml");
    assert!(mpc.contains("center = [0.45, 0.0, 0.45]"));
    assert_bad(
        "center_4.toml",
        &mpc.replace(
            "center = [0.45, 0.0, 0.45]",
            "center = [0.45, 0.0, 0.45, 1.0]",
        ),
        &[
            "center_4.toml",
            "invalid length 4, expected 3 numbers (x, y, z)",
        ],
    );
    // A limit penalty on a URDF joint without lower/upper limits (read as [0, 0]).
    let unlimited = one_joint_urdf(
        "unlimited.urdf",
        r#"type="revolute"><axis xyz="0 1 0"/><limit effort="5" velocity="2"/>"#,
    );
    let text = one_joint_file(&unlimited, "[0.0]", "position_limits = 10.0\n");
    assert_bad(
        "unlimited.toml",
        &text,
        &[
            "unlimited.toml",
            "weights.position_limits",
            "'elbow'",
            "[0, 0]",
        ],
    );
    // The same file without the penalty solves.
    let p = write_problem(
        "unlimited_ok.toml",
        &text.replace("position_limits = 10.0", "position_limits = 0.0"),
    );
    assert_eq!(
        ddpkit(&["solve", p.to_str().unwrap()]).status.code(),
        Some(0)
    );
}

/// The `[solver]` table's settings reach the solver: the file's values are the loaded
/// `Settings`, and the iteration log shows the file's λ and line search.
#[test]
fn problem_file_solver_settings() {
    let text = panda_file().replace(
        "max_iterations = 500",
        "max_iterations = 3\nlambda_init = 0.5\nlambda_min = 1e-3\nlambda_max = 1e8\n\
         lambda_factor = 3.0\nline_search_steps = 1\narmijo = 0.25\nthreads = 2",
    );
    let p = write_problem("settings.toml", &text);
    let pf = ddpkit::problem_file::ProblemFile::load(&p).unwrap();
    let want = ddpkit::ocp::Settings::default()
        .with_max_iterations(3)
        .with_lambda_init(0.5)
        .with_lambda_min(1e-3)
        .with_lambda_max(1e8)
        .with_lambda_factor(3.0)
        .with_line_search_steps(1)
        .with_armijo(0.25)
        .with_threads(2);
    assert_eq!(pf.settings, want);
    assert_eq!(pf.ddp, ddpkit::harness::DdpTuning::default());
    // Three iterations do not converge: exit code 1, the JSON on stdout all the same.
    let out = ddpkit(&["solve", p.to_str().unwrap(), "--json"]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let ilqr = solver(&doc, "ilqr");
    assert_eq!(ilqr["status"], "iteration-limit");
    let log = ilqr["log"].as_array().unwrap();
    assert_eq!(log.len(), 3);
    // The first pass factors at λ_init; after an accepted step λ falls by Δ₀ = 3 to 1/6.
    assert_eq!(log[0]["lambda"], 0.5);
    // One line-search step: α is 1 or the step is rejected (α = 0).
    for l in log {
        let a = l["alpha"].as_f64().unwrap();
        assert!(a == 1.0 || a == 0.0, "{l}");
    }
    assert_eq!(log[0]["accepted"], true, "{}", log[0]);
    assert!(
        (log[1]["lambda"].as_f64().unwrap() - 0.5 / 3.0).abs() < 1e-15,
        "{}",
        log[1]
    );
}

/// `[solver]`'s `tau` and `second_order` reach DDP: τ = 0 never leaves the Gauss–Newton phase
/// (`ddp` is then iLQR, iterate for iterate), a huge τ switches at the first pass (`ddp` is then
/// `ddp-exact`), and the tensor path agrees with the contracted one.
#[test]
fn problem_file_ddp_tuning() {
    let run = |name: &str, solvers: &str, extra: &str, edit: &dyn Fn(String) -> String| {
        let text = edit(panda_file()).replace(
            "solvers = [\"ilqr\", \"ddp\"]",
            &format!("solvers = {solvers}\n{extra}"),
        );
        let p = write_problem(name, &text);
        let out = ddpkit(&["solve", p.to_str().unwrap(), "--json"]);
        assert!(
            matches!(out.status.code(), Some(0 | 1)),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<Value>(&out.stdout).unwrap()
    };
    let phases = |s: &Value| -> Vec<String> {
        s["log"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l["phase"].as_str().unwrap().to_string())
            .collect()
    };
    let same = |a: &Value, b: &Value| {
        assert_eq!(a["iterations"], b["iterations"]);
        assert_eq!(a["cost"].as_f64(), b["cost"].as_f64());
        let lam = |s: &Value| -> Vec<f64> {
            s["log"]
                .as_array()
                .unwrap()
                .iter()
                .map(|l| l["lambda"].as_f64().unwrap())
                .collect()
        };
        assert_eq!(lam(a), lam(b));
    };
    let keep = |t: String| t;
    // τ = 0: Gauss–Newton throughout.
    let doc = run("tau0.toml", "[\"ilqr\", \"ddp\"]", "tau = 0.0", &keep);
    let (il, dd) = (solver(&doc, "ilqr"), solver(&doc, "ddp"));
    assert!(
        phases(dd).iter().all(|p| p == "gauss-newton"),
        "{:?}",
        phases(dd)
    );
    same(il, dd);
    // τ = 1e9: exact from the first iteration.
    let doc = run(
        "tau_huge.toml",
        "[\"ddp\", \"ddp-exact\"]",
        "tau = 1e9",
        &keep,
    );
    let (dd, ex) = (solver(&doc, "ddp"), solver(&doc, "ddp-exact"));
    assert!(phases(dd).iter().all(|p| p == "exact"), "{:?}", phases(dd));
    assert_eq!(dd["converged"], true);
    same(dd, ex);
    // The default τ mixes both phases (10 iterations, 3 exact, in docs/problems.md).
    let doc = run("tau_default.toml", "[\"ddp\"]", "", &keep);
    let ph = phases(solver(&doc, "ddp"));
    assert!(ph.iter().any(|p| p == "exact") && ph.iter().any(|p| p == "gauss-newton"));
    // The tensor path: the same iterations as the contracted one, on a short horizon.
    let short = |t: String| {
        t.replace("horizon = 100", "horizon = 20")
            .replace("max_iterations = 500", "max_iterations = 4")
    };
    let c = run(
        "contracted.toml",
        "[\"ddp-exact\"]",
        "second_order = \"contracted\"",
        &short,
    );
    let t = run(
        "tensor.toml",
        "[\"ddp-exact\"]",
        "second_order = \"tensor\"",
        &short,
    );
    let loaded = |name: &str| {
        let p = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join("problems")
            .join(name);
        ddpkit::problem_file::ProblemFile::load(p).unwrap().ddp
    };
    assert_eq!(
        loaded("tensor.toml").path,
        ddpkit::ddp::SecondOrderPath::Tensor
    );
    assert_eq!(
        loaded("contracted.toml").path,
        ddpkit::ddp::SecondOrderPath::Contracted
    );
    assert_eq!(loaded("tau_huge.toml").tau, 1e9);
    let (c, t) = (solver(&c, "ddp-exact"), solver(&t, "ddp-exact"));
    assert_eq!(c["iterations"], 4);
    assert_eq!(c["iterations"], t["iterations"]);
    let (jc, jt) = (c["cost"].as_f64().unwrap(), t["cost"].as_f64().unwrap());
    assert!(rel(jc, jt) <= 1e-9, "{jc} vs {jt}");
    // Bad values name the field.
    let base = panda_file();
    for (line, needles) in [
        ("tau = -1.0", &["field 'solver.tau'", "-1"][..]),
        ("tau = nan", &["field 'solver.tau'", "NaN"][..]),
        // Printed as the settings are, not as 309 digits.
        ("tau = -1e308", &["field 'solver.tau'", "tau = -1e308:"][..]),
        (
            "second_order = \"hessian\"",
            &[
                "field 'solver.second_order'",
                "'hessian'",
                "contracted or tensor",
            ][..],
        ),
    ] {
        let mut n = vec!["bad_tuning.toml"];
        n.extend_from_slice(needles);
        assert_bad(
            "bad_tuning.toml",
            &base.replace(
                "max_iterations = 500",
                &format!("max_iterations = 500\n{line}"),
            ),
            &n,
        );
    }
}

/// `ddpkit mpc FILE`: the file's window and circle, and its `[solver]` settings for the
/// window solver (a λ starting at 10⁶ makes the two iterations per step gradient steps, which
/// leave the end effector far from the circle: an RMS error over 0.5 s of 0.183 m against
/// 0.058 m, measured 2026-12-17).
#[test]
fn mpc_problem_file_uses_its_solver_settings() {
    let text = example_file("panda_mpc.toml");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mpc_out");
    let report = |name: &str, text: &str| {
        let p = write_problem(name, text);
        let out = ddpkit(&[
            "mpc",
            p.to_str().unwrap(),
            "--duration",
            "0.5",
            "--json",
            "--out",
            dir.to_str().unwrap(),
        ]);
        json(&out)
    };
    let plain = report("mpc_plain.toml", &text);
    assert_eq!(plain["steps"], 50);
    let stiff = report(
        "mpc_stiff.toml",
        &format!("{text}\n[solver]\nlambda_init = 1e6\nlambda_min = 1e5\n"),
    );
    assert_eq!(stiff["steps"], 50);
    let rms = |r: &Value| r["error_rms"].as_f64().unwrap();
    assert!(
        rms(&stiff) > 2.0 * rms(&plain),
        "{} vs {}",
        rms(&stiff),
        rms(&plain)
    );
    // A bad setting is the file's error.
    assert_bad(
        "mpc_bad.toml",
        &format!("{text}\n[solver]\narmijo = 2.0\n"),
        &["mpc_bad.toml", "field 'solver.armijo'", "armijo = 2"],
    );
}

/// A run whose simulated plant diverges (100 rad/s on the first joint at the start) is a run
/// outcome, exit code 1 with the step named on stdout and in the JSON, not bad input (it once
/// ended as `error: x0[0] = NaN is not finite`, exit 2).
#[test]
fn mpc_diverging_plant_exits_1() {
    let text = example_file("panda_mpc.toml").replace(
        "guess = \"gravity\"",
        "guess = \"gravity\"\nv0 = [100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
    );
    assert!(text.contains("v0 = [100.0"));
    let p = write_problem("mpc_diverging.toml", &text);
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mpc_diverging_out");
    let (p, dir) = (p.to_str().unwrap(), dir.to_str().unwrap());
    let out = ddpkit(&["mpc", p, "--duration", "1", "--out", dir]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("the simulated state is not finite after control step"),
        "{stdout}"
    );
    assert!(stdout.contains("window solves ended in"), "{stdout}");
    let out = ddpkit(&["mpc", p, "--duration", "1", "--out", dir, "--json"]);
    assert_eq!(out.status.code(), Some(1));
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let k = doc["diverged_at_step"].as_u64().expect("a step number");
    assert_eq!(doc["steps"].as_u64(), Some(k));
    assert!(doc["failed_solves"].as_u64().unwrap() >= 1);
}

/// `weights.position_limits` turns on the joint-limit penalty: both solvers converge to the
/// same, costlier optimum (panda-reach's unpenalized one leaves joint 6's limits).
#[test]
fn problem_file_position_limits() {
    let p = write_problem(
        "limits.toml",
        &panda_file().replace(
            "terminal = 1000.0",
            "terminal = 1000.0\nposition_limits = 1e4",
        ),
    );
    let doc = json(&ddpkit(&["solve", p.to_str().unwrap(), "--json"]));
    let j = agreed_cost(&doc);
    assert!(j > PANDA_OPT + 0.1, "{j}");
}

#[test]
fn non_utf8_and_empty_problem_files_exit_2() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("problems");
    std::fs::create_dir_all(&dir).unwrap();
    let bin = dir.join("binary.toml");
    std::fs::write(&bin, [0x5b, 0x72, 0xff, 0xfe, 0x00, 0x5d]).unwrap();
    let empty = dir.join("empty.toml");
    std::fs::write(&empty, "").unwrap();
    // A missing table is located at the top level, not at "line 1, column 1" quoting the
    // file's first line (before session 20; a comment there was quoted).
    let no_weights = dir.join("no_weights.toml");
    let text = panda_file();
    let (i, j) = (
        text.find("[weights]").unwrap(),
        text.find("[solver]").unwrap(),
    );
    std::fs::write(&no_weights, format!("{}{}", &text[..i], &text[j..])).unwrap();
    for (p, needle) in [
        (&bin, "UTF-8"),
        (
            &empty,
            "empty.toml: the top-level table: missing field `robot`",
        ),
        (
            &no_weights,
            "no_weights.toml: the top-level table: missing field `weights`",
        ),
    ] {
        let out = ddpkit(&["solve", p.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(
            err.contains(p.file_name().unwrap().to_str().unwrap()),
            "{err}"
        );
        assert!(err.contains(needle), "'{needle}' not in {err}");
        assert!(!err.contains("panicked"));
    }
}

#[test]
fn unknown_problem_and_solver_names() {
    let out = ddpkit(&["compare", "cartpole"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown problem 'cartpole'"));
    let out = ddpkit(&["compare", "pendulum", "--solvers", "ilqr,sqp"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown solver 'sqp'"));
}

#[test]
fn bench_json_has_the_documented_fields() {
    let out = ddpkit(&[
        "bench",
        "pendulum",
        "--solver",
        "ddp-exact",
        "--trials",
        "3",
        "--solve-trials",
        "2",
        "--json",
    ]);
    let doc = json(&out);
    for key in [
        "iter_ms_median",
        "iter_ms_min",
        "derivatives_ms_median",
        "backward_ms_median",
        "forward_ms_median",
        "rest_ms_median",
        "solve_ms_median",
        "cost",
        "one_pass_iter_ms_median",
    ] {
        let v = doc[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key}: {}", doc[key]));
        assert!(v.is_finite() && v > 0.0, "{key} = {v}");
    }
    assert_eq!(doc["problem"], "pendulum");
    assert_eq!(doc["solver"], "ddp-exact");
    assert_eq!(doc["threads"], 1);
    assert_eq!(doc["trials"], 3);
    let iterations = doc["iterations"].as_u64().unwrap();
    let passes = doc["backward_passes"].as_u64().unwrap();
    let one_pass = doc["one_pass_iterations"].as_u64().unwrap();
    assert!(iterations > 0 && passes >= 1);
    // Two solves of `iterations` iterations each, some of which may have raised λ.
    assert!(
        one_pass > 0 && one_pass <= 2 * iterations,
        "{one_pass} of 2 × {iterations}"
    );
    assert!(doc["iter_ms_min"].as_f64() <= doc["iter_ms_median"].as_f64());
    // The rest (the nominal's rollout and cost) is part of the iteration, not all of it.
    assert!(doc["rest_ms_median"].as_f64() < doc["iter_ms_median"].as_f64());
}

/// Sizes that would only end in an allocation failure are typed errors (exit 2, one line
/// naming the field), checked before anything is allocated by them.
#[test]
fn oversized_runs_exit_2_before_allocating() {
    // 1e302 steps of 10 ms; and 10⁹ s, 10¹¹ steps (about 2.4 TB of targets before the fix).
    for (d, shown) in [("1e300", "1e300"), ("1e9", "1000000000")] {
        let out = ddpkit(&["mpc", "--duration", d]);
        one_line(
            &out,
            &[
                "field '--duration'",
                &format!("duration {shown} s at dt = 0.01 s"),
                "expected 1 to 1000000",
            ],
        );
    }
    // A negative value is the flag's value, not another flag (clap took `-1` for one).
    let out = ddpkit(&["mpc", "--duration", "-1"]);
    one_line(&out, &["field '--duration'", "-1 is not a positive time"]);
    let out = ddpkit(&["bench", "pendulum", "--dt", "-1e308"]);
    one_line(
        &out,
        &["field '--dt'", "dt = -1e308", "finite time step > 0"],
    );
    let text = example_file("panda_mpc.toml");
    let mpc_file = |name: &str, text: &str| {
        let p = write_problem(name, text);
        ddpkit(&["mpc", p.to_str().unwrap()])
    };
    // A tiny dt: 5 s / 1e-300 s.
    let out = mpc_file(
        "mpc_tiny_dt.toml",
        &text.replace("dt = 0.01", "dt = 1e-300"),
    );
    one_line(&out, &["mpc.duration", "expected 1 to 1000000"]);
    // A horizon beyond MAX_HORIZON: refused when the file is loaded, naming the file and the
    // field (before session 24 only at build time, as `invalid setting horizon`).
    for horizon in ["10000001", "9223372036854775807"] {
        let out = mpc_file(
            "mpc_long_horizon.toml",
            &text.replace("horizon = 30", &format!("horizon = {horizon}")),
        );
        one_line(
            &out,
            &[
                "mpc_long_horizon.toml: field 'task.horizon': ",
                &format!("{horizon} knots: expected at most 10,000,000 (MAX_HORIZON)"),
            ],
        );
    }
    // A horizon whose solver workspace exceeds the default 8 GiB (10⁶ Panda knots, about
    // 13.5 GB): refused before the problem is built (tests/allocations.rs counts that); and
    // the same file with a smaller limit of its own.
    let out = mpc_file(
        "mpc_workspace.toml",
        &text.replace("horizon = 30", "horizon = 1000000"),
    );
    one_line(
        &out,
        &[
            "mpc_workspace.toml: horizon N = 1000000 (nx = 14, nu = 7)",
            "max_workspace_bytes = 8589934592 (8192.0 MiB)",
        ],
    );
    let long = panda_file().replace("horizon = 100", "horizon = 1000000");
    let p = write_problem("long_horizon.toml", &long);
    use ddpkit::bench::BenchRequest;
    use ddpkit::harness::SolverKind;
    let bench_ilqr = |file: &Path| {
        let mut r = BenchRequest::new(file.to_str().unwrap(), SolverKind::Ilqr);
        r.trials = 1;
        r
    };
    let solve_msg = solve_refusal(&p);
    let bench_msg = bench_refusal(&bench_ilqr(&p));
    // About 12.9 GiB for `solve`'s iLQR solver (13.5 KB per knot), and bench holds two: twice
    // that, to the rounding of the one-decimal figures.
    let (one, two) = (about_mib(&solve_msg), about_mib(&bench_msg));
    assert!((12_000.0..14_000.0).contains(&one), "{solve_msg}");
    assert!(
        (two - 2.0 * one).abs() <= 0.2,
        "{bench_msg} against {solve_msg}"
    );
    for (args, msg) in [
        (vec!["solve"], &solve_msg),
        (vec!["bench", "--solver", "ilqr"], &bench_msg),
    ] {
        let mut args = args;
        args.insert(1, p.to_str().unwrap());
        let out = ddpkit(&args);
        one_line(
            &out,
            &[
                "long_horizon.toml: horizon N = 1000000 (nx = 14, nu = 7)",
                &about(msg),
                "max_workspace_bytes = 8589934592 (8192.0 MiB)",
            ],
        );
    }
    // A flag's own error is not the file's: `--threads` on bench and `--duration` on mpc give
    // their messages without the file's name. An error of the file's problem as a flag
    // changed it names both (the file's `max_workspace_bytes` against `--horizon`'s N; before
    // session 20 the file was not named).
    let plain = write_problem("bench_flags.toml", &panda_file());
    let file_named = |out: &Output| String::from_utf8_lossy(&out.stderr).contains(".toml");
    let file = plain.to_str().unwrap();
    let out = ddpkit(&["bench", file, "--solver", "ilqr", "--horizon", "1000000"]);
    one_line(
        &out,
        &[
            &format!("error: {file} with --horizon 1000000: horizon N = 1000000"),
            "max_workspace_bytes",
        ],
    );
    let out = ddpkit(&["bench", file, "--solver", "ilqr", "--threads", "0"]);
    one_line(
        &out,
        &[
            "field '--threads': invalid setting threads = 0",
            "between 1 and 1024",
        ],
    );
    assert!(!file_named(&out));
    let p = write_problem("mpc_flag_duration.toml", &text);
    let out = ddpkit(&["mpc", p.to_str().unwrap(), "--duration", "1e9"]);
    one_line(&out, &["field '--duration'", "expected 1 to 1000000"]);
    assert!(!file_named(&out));
    // The file's window too large for the default limit, with `--duration`: both named.
    let p = write_problem(
        "mpc_flag_and_workspace.toml",
        &text.replace("horizon = 30", "horizon = 1000000"),
    );
    let out = ddpkit(&["mpc", p.to_str().unwrap(), "--duration", "2"]);
    one_line(
        &out,
        &[
            "mpc_flag_and_workspace.toml with --duration 2: horizon N = 1000000",
            "max_workspace_bytes",
        ],
    );
    // A duration shorter than half a step: zero steps, with the figures.
    let out = ddpkit(&["mpc", "--duration", "1e-9"]);
    one_line(
        &out,
        &["field '--duration': duration 1e-9 s at dt = 0.01 s is 0 steps: expected 1 to 1000000"],
    );
    let small = panda_file().replace(
        "max_iterations = 500",
        "max_iterations = 500\nmax_workspace_bytes = 1000000",
    );
    let p = write_problem("small_workspace_limit.toml", &small);
    let out = ddpkit(&["solve", p.to_str().unwrap()]);
    one_line(&out, &["horizon N = 100", "max_workspace_bytes = 1000000"]);
    // `solve` keeps the iLQR result while DDP runs: iLQR's 2.75 MB (1.35 MB per knot, 1.4 MB
    // of engines and buffers) fits 3 MB, DDP with the result kept (1.49 MB and 1.87 MB) does
    // not, and the run is refused before iLQR starts.
    let kept = panda_file().replace(
        "max_iterations = 500",
        "max_iterations = 500\nmax_workspace_bytes = 3000000",
    );
    assert!(kept.contains(r#"solvers = ["ilqr", "ddp"]"#));
    let p = write_problem("kept_result_limit.toml", &kept);
    let out = ddpkit(&["solve", p.to_str().unwrap()]);
    let msg = solve_refusal(&p);
    // The figure is DDP's own and the iLQR result (with its end-effector path) kept beside it.
    let pf = ddpkit::problem_file::ProblemFile::load(&p).unwrap();
    let built = pf.spec.build().unwrap();
    let refused_bytes = |r: Result<(), ddpkit::ocp::ProblemError>| match r {
        Err(ddpkit::ocp::ProblemError::WorkspaceTooLarge { bytes, .. }) => bytes,
        Err(e) => panic!("{e}"),
        Ok(()) => panic!("not refused"),
    };
    let ddp_alone = refused_bytes(
        ddpkit::ddp::ddp(
            &built.problem,
            pf.settings.clone(),
            SolverKind::Ddp.ddp_options_with(pf.ddp).unwrap(),
        )
        .map(drop),
    );
    let kept = ddpkit::ocp::result_bytes(14, 7, 100) + 24 * 100;
    assert_eq!(
        about(&msg),
        format!("about {:.1} MiB", (ddp_alone + kept) as f64 / 1048576.0)
    );
    one_line(
        &out,
        &[
            "horizon N = 100",
            &about(&msg),
            "max_workspace_bytes = 3000000",
        ],
    );
    assert!(out.stdout.is_empty(), "a solver ran before the refusal");
    // `bench` holds two solvers: one iLQR solver (2.75 MB) fits 4 MB, its two do not.
    let two = panda_file().replace(
        "max_iterations = 500",
        "max_iterations = 500\nmax_workspace_bytes = 4000000",
    );
    let p = write_problem("two_solvers_limit.toml", &two);
    let out = ddpkit(&[
        "bench",
        p.to_str().unwrap(),
        "--solver",
        "ilqr",
        "--trials",
        "1",
    ]);
    let msg = bench_refusal(&bench_ilqr(&p));
    // Exactly twice one iLQR solver's figure (its workspace, engines and buffers).
    let pf = ddpkit::problem_file::ProblemFile::load(&p).unwrap();
    let built = pf.spec.build().unwrap();
    // (one solver fits the 4 MB: its figure from a limit of 1 byte)
    let tiny = pf.settings.clone().with_max_workspace_bytes(1);
    let one = refused_bytes(ddpkit::ilqr::ilqr(&built.problem, tiny).map(drop));
    assert_eq!(
        about(&msg),
        format!("about {:.1} MiB", (2 * one) as f64 / 1048576.0)
    );
    one_line(
        &out,
        &[
            "horizon N = 100",
            &about(&msg),
            "max_workspace_bytes = 4000000",
        ],
    );
    // A frequency whose angle overflows: the circle's targets are not finite.
    let out = mpc_file(
        "mpc_frequency.toml",
        &text.replace("frequency = 0.5", "frequency = 1e308"),
    );
    one_line(&out, &["field 'mpc'", "target", "frequency 1e308"]);
    // Trial counts.
    let max = usize::MAX.to_string();
    for flag in ["--trials", "--solve-trials"] {
        let out = ddpkit(&["bench", "pendulum", "--solver", "ilqr", flag, &max]);
        one_line(&out, &[flag, "expected at most 1000000"]);
    }
    // The counts are checked before the problem is built: not the horizon's error here.
    let out = ddpkit(&[
        "bench",
        "pendulum",
        "--solver",
        "ilqr",
        "--horizon",
        "0",
        "--trials",
        &max,
    ]);
    one_line(&out, &["--trials", "expected at most 1000000"]);
    // The pendulums' horizon and time step, checked before their build: the workspace of 10⁷
    // knots (two ddp-exact solvers), MAX_HORIZON, and a dt that is not a time step.
    let bench = |problem: &str, flag: &str, value: &str| {
        ddpkit(&["bench", problem, "--solver", "ddp-exact", flag, value])
    };
    let mut req = BenchRequest::new("pendulum", SolverKind::DdpExact);
    req.horizon = Some(10_000_000);
    let msg = bench_refusal(&req);
    // Two solvers' 2.6 KB per knot: about 50 GiB.
    assert!((45_000.0..55_000.0).contains(&about_mib(&msg)), "{msg}");
    one_line(
        &bench("pendulum", "--horizon", "10000000"),
        &[
            "horizon N = 10000000 (nx = 2, nu = 1)",
            &about(&msg),
            "max_workspace_bytes = 8589934592",
        ],
    );
    one_line(
        &bench("swingup", "--horizon", "10000001"),
        &["field '--horizon': invalid setting horizon = 10000001: expected at most 10,000,000 knots"],
    );
    // The flags are named (session 19), the horizon's lower end too.
    one_line(
        &bench("panda-reach", "--horizon", "0"),
        &["field '--horizon'", "at least one control knot"],
    );
    for dt in ["0", "-0.01", "NaN", "inf"] {
        let out = ddpkit(&["bench", "swingup", &format!("--dt={dt}")]);
        let expected =
            format!("field '--dt': invalid setting dt = {dt}: expected a finite time step > 0");
        one_line(&out, &[&expected]);
    }
    // Printed as the settings are (as DDP's tau is), not as 309 digits.
    one_line(
        &ddpkit(&["bench", "swingup", "--dt=-1e308"]),
        &["field '--dt': invalid setting dt = -1e308: expected a finite time step > 0"],
    );
    let out = ddpkit(&["compare", "pendulum", "--max-iterations", "0"]);
    one_line(&out, &["field '--max-iterations'", "max_iterations = 0"]);
    assert!(out.stdout.is_empty(), "no problem ran");
}

/// A run shorter than 1 s has no figures "after 1 s": the text says so and the JSON fields are
/// null (before session 20 both fell back to the last step under the "after 1 s" label). A
/// run of exactly 1 s has them, from its last step.
#[test]
fn mpc_runs_shorter_than_a_second_have_no_settled_figures() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mpc_short_out");
    let dir = dir.to_str().unwrap();
    let out = ddpkit(&["mpc", "--duration", "0.05", "--out", dir]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("(the run is shorter than 1 s: no figures after it)"),
        "{stdout}"
    );
    assert!(!stdout.contains("after 1 s: RMS"), "{stdout}");
    let out = ddpkit(&["mpc", "--duration", "0.05", "--out", dir, "--json"]);
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["steps"].as_u64(), Some(5));
    assert!(doc["error_rms_after_1s"].is_null(), "{doc}");
    assert!(doc["error_max_after_1s"].is_null(), "{doc}");
    assert!(
        doc["error_rms"].as_f64().unwrap() > 0.1,
        "{doc}: still in the approach"
    );
    // 0.99 s: 99 steps, e_t for t = 0 … 99, none at t ≥ 100.
    let out = ddpkit(&["mpc", "--duration", "0.99", "--out", dir, "--json"]);
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["steps"].as_u64(), Some(99));
    assert!(doc["error_rms_after_1s"].is_null(), "{doc}");
    assert!(doc["error_max_after_1s"].is_null(), "{doc}");
    let out = ddpkit(&["mpc", "--duration", "1", "--out", dir, "--json"]);
    let doc: Value = serde_json::from_slice(&out.stdout).unwrap();
    let (rms, max) = (
        doc["error_rms_after_1s"].as_f64().expect("a number at 1 s"),
        doc["error_max_after_1s"].as_f64().expect("a number at 1 s"),
    );
    assert_eq!(rms, max, "one step, t = 100");
    assert!(rms > 0.0, "{doc}");
}

/// Control characters in an echoed value (a NUL, a terminal escape, CR and LF in a URDF path) are
/// printed as escapes, not sent to the terminal raw (before session 20 they were).
#[test]
fn control_characters_in_errors_are_escaped() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/problems/panda_reach.toml"),
    )
    .unwrap();
    let line = "urdf = \"../../crates/ddpkit-rbd/models/panda_arm.urdf\"";
    assert!(text.contains(line));
    let text = text.replace(line, "urdf = \"pan\\u0000da\\u001b[31m\\r\\n.urdf\"");
    let p = write_problem("control_characters.toml", &text);
    let out = ddpkit(&["solve", p.to_str().unwrap()]);
    one_line(
        &out,
        &["robot.urdf", "pan\\u{0}da\\u{1b}[31m\\u{d}\\u{a}.urdf"],
    );
    assert!(
        !out.stderr
            .iter()
            .any(|&b| b == 0 || b == 0x1b || b == b'\r'),
        "{:?}",
        String::from_utf8_lossy(&out.stderr)
    );
}
