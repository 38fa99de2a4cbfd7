//! A hostile world (issue 22, part A), on real processes: a device time from the far future, the
//! extremes of every number of the configuration, inputs no retry can fix, a relaunch over the
//! files of an earlier session, a service stopped with SIGSTOP.

use crate::util::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::{Duration, Instant};

const WATCHDOG: Duration = Duration::from_secs(90);

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The filter's inclination error over `file` (`attitude eval --json`), degrees: (RMSE, max).
fn inclination_error_deg(sb: &Sandbox, file: &str) -> (f64, f64) {
    let out = sb.run(&["eval", file, "--json"], WATCHDOG);
    assert_success(&out);
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).expect("eval JSON");
    let inc = &e["accuracy"]["filter"]["inclination"];
    let deg = |v: &serde_json::Value| v.as_f64().unwrap_or_else(|| panic!("no figure in {e:#}"));
    (deg(&inc["rmse_deg"]), deg(&inc["max_deg"]))
}

/// Replaces field `column` of data row `row` (0 = the first after the header) of a CSV.
fn set_csv_field(text: &str, row: usize, column: &str, value: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let at = lines[0]
        .split(',')
        .position(|c| c == column)
        .unwrap_or_else(|| panic!("no column {column} in {}", lines[0]));
    let mut fields: Vec<String> = lines[row + 1].split(',').map(str::to_owned).collect();
    fields[at] = value.to_owned();
    lines[row + 1] = fields.join(",");
    lines.join("\n") + "\n"
}

#[test]
fn one_device_time_from_the_far_future_is_a_new_time_base_not_a_frozen_filter() {
    // GIVEN a 10 s CSV of a moving IMU, and the same with one row stamped t_ns = 2⁶³ − 1
    let sb = Sandbox::new("farfuture");
    let out = sb.run(
        &[
            "synth",
            "--profile",
            "paper-sim2",
            "--rate",
            "100",
            "--duration",
            "10",
            "-o",
            "good.csv",
        ],
        WATCHDOG,
    );
    assert_success(&out);
    let good = std::fs::read_to_string(sb.path("good.csv")).unwrap();
    let mut bad = set_csv_field(&good, 300, "t_ns", "9223372036854775807");
    if good
        .lines()
        .next()
        .is_some_and(|h| h.split(',').any(|c| c == "t_s"))
    {
        bad = set_csv_field(&bad, 300, "t_s", "9223372036.854775807");
    }
    std::fs::write(sb.path("bad.csv"), bad).unwrap();

    // WHEN both are fused
    let fused_good = sb.run(&["fuse", "good.csv", "-o", "good.mcap"], WATCHDOG);
    assert_success(&fused_good);
    let fused_bad = sb.run(&["fuse", "bad.csv", "-o", "bad.mcap"], WATCHDOG);
    assert_success(&fused_bad);

    // THEN the jump is reported: out to the bad row and back, two new time bases,
    let report = stdout(&fused_bad);
    assert!(report.contains("time jumps 2"), "{report}");
    assert!(
        stderr(&fused_bad).contains("time jumped"),
        "{}",
        stderr(&fused_bad)
    );
    assert!(stdout(&fused_good).contains("time jumps 0"));
    // AND the first attitude of each is flagged RESET, and no later one is frozen,
    let rec = sb.read_recording("bad.mcap");
    let status_of = |seq: u64| rec.attitudes.iter().find(|a| a.seq == seq).unwrap().status;
    assert!(status_of(300).contains(shared::AttitudeStatus::RESET));
    assert!(status_of(301).contains(shared::AttitudeStatus::RESET));
    let not_advancing = rec
        .attitudes
        .iter()
        .filter(|a| {
            a.status
                .contains(shared::AttitudeStatus::TIME_NOT_ADVANCING)
        })
        .count();
    assert_eq!(not_advancing, 0);
    // AND the inclination error stays what it is without the bad row.
    let (good_rmse, good_max) = inclination_error_deg(&sb, "good.mcap");
    let (bad_rmse, bad_max) = inclination_error_deg(&sb, "bad.mcap");
    eprintln!(
        "fault-matrix: one CSV row t_ns = 2^63-1 (fuse) | inclination RMSE {bad_rmse:.3}° \
         (max {bad_max:.3}°) against {good_rmse:.3}° ({good_max:.3}°) without it | 2 time \
         jumps, 2 attitudes flagged RESET"
    );
    assert!(bad_rmse < good_rmse + 0.05, "{bad_rmse} vs {good_rmse}");
    assert!(bad_max < good_max + 0.5, "{bad_max} vs {good_max}");

    // AND live, replayed through the three processes, the fuser logs the jumps, counts them in
    // its /diagnostics and the run summary says so.
    assert_success(&sb.run(&["import", "csv", "bad.csv", "-o", "in.mcap"], WATCHDOG));
    let args = ["run", "--source", "replay:in.mcap", "--speed", "max"];
    let (out, live) = sb.run_recording(&args, "live.mcap", WATCHDOG);
    assert!(
        stderr(&out).contains("device time jumped"),
        "{}",
        stderr(&out)
    );
    assert!(stdout(&out).contains("time jumps 2"), "{}", stdout(&out));
    let fuser_final = live
        .health
        .iter()
        .rev()
        .find(|h| h.role == shared::ProcessRole::Fuser as u32 && h.final_report == 1)
        .expect("the fuser's final report");
    assert_eq!(fuser_final.time_jumps, 2);
}

/// Every numeric key of `config default` (set, or shown commented out), with the line that sets
/// it: (table, key, line index, whether the value is an array).
fn numeric_keys(text: &str) -> Vec<(String, String, usize, bool)> {
    let mut table = String::new();
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = name.to_owned();
            continue;
        }
        let body = line.strip_prefix('#').unwrap_or(line);
        let Some((key, value)) = body.split_once(" = ") else {
            continue;
        };
        if !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            continue;
        }
        let number = |v: &str| v.trim().parse::<f64>().is_ok();
        let array = value.starts_with('[')
            && value.ends_with(']')
            && !value.contains('{')
            && value[1..value.len() - 1].split(',').all(number);
        if number(value) || array {
            out.push((table.clone(), key.to_owned(), i, array));
        }
    }
    out
}

/// The default file with each line `at` replaced by `key = value`, and the run kept short.
fn with_values(text: &str, values: &[(usize, String, String)]) -> String {
    let mut table = String::new();
    text.lines()
        .enumerate()
        .map(|(i, line)| {
            if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                table = name.to_owned();
            }
            if let Some((_, key, value)) = values.iter().find(|(at, ..)| *at == i) {
                format!("{key} = {value}")
            } else if table == "reader.synthetic" && line == "duration_s = 10.0" {
                // A short run, unless this is the key tested.
                "duration_s = 0.3".to_owned()
            } else {
                line.to_owned()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// One numeric key set to one extreme: (line, `table.key`, key, value).
type Case = (usize, String, String, String);

/// Runs `attitude run` on `cases` together; asserts it stops cleanly (on SIGINT after 4 s if
/// it runs that long). A set `config check` refuses as a whole (values that only clash with
/// each other) is split in two and each half run.
fn run_cases(sb: &Sandbox, default: &str, cases: &[Case], runs: &mut usize) {
    if cases.is_empty() {
        return;
    }
    let values: Vec<(usize, String, String)> = cases
        .iter()
        .map(|(at, _, k, v)| (*at, k.clone(), v.clone()))
        .collect();
    let described = cases
        .iter()
        .map(|(_, full, _, v)| format!("{full} = {v}"))
        .collect::<Vec<_>>()
        .join(", ");
    let name = format!("run{runs}-{}.toml", cases[0].0);
    std::fs::write(sb.path(&name), with_values(default, &values)).unwrap();
    let check = sb.run(&["config", "check", &name], WATCHDOG);
    if check.status.code() == Some(2) && cases.len() > 1 {
        let (a, b) = cases.split_at(cases.len() / 2);
        run_cases(sb, default, a, runs);
        run_cases(sb, default, b, runs);
        return;
    }
    assert!(check.status.success(), "{described}: {}", stderr(&check));
    *runs += 1;
    let output = format!("run{runs}.mcap");
    let mut run = sb.spawn_captured(&["run", "--config", &name, "--output", &output]);
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(4) && run.try_wait().unwrap().is_none() {
        std::thread::sleep(Duration::from_millis(20));
    }
    if run.try_wait().unwrap().is_none() {
        signal(&run, libc::SIGINT);
    }
    let out = wait_output(run, WATCHDOG);
    let err = stderr(&out);
    assert!(
        out.status.success() && !err.contains("panicked"),
        "{described}: run ended {:?}: {err}",
        out.status
    );
}

#[test]
fn no_extreme_value_of_any_number_of_the_configuration_panics_check_or_run() {
    // GIVEN the documented default configuration, and every numeric key in it
    let sb = Sandbox::new("extremes");
    let default = attitude::config::DEFAULT_TOML;
    let keys = numeric_keys(default);
    assert!(keys.len() > 80, "{} numeric keys", keys.len());
    let extremes = ["0", "-1", "1e20", "1e300", "nan", "inf"];
    let mut refused = 0;
    let mut accepted: BTreeMap<&str, Vec<Case>> = BTreeMap::new();
    for (table, key, at, array) in &keys {
        for x in extremes {
            // WHEN one of them is set to an extreme (every element of an array)
            let value = if *array {
                let n = default.lines().nth(*at).unwrap().matches(',').count() + 1;
                format!("[{}]", vec![x; n].join(", "))
            } else {
                x.to_owned()
            };
            let text = with_values(default, &[(*at, key.clone(), value.clone())]);
            let name = format!("c{at}-{x}.toml");
            std::fs::write(sb.path(&name), &text).unwrap();
            let check = sb.run(&["config", "check", &name], WATCHDOG);
            let err = stderr(&check);
            let full_key = format!("{table}.{key}");
            // THEN `config check` either refuses it, exit 2 naming the key,
            match check.status.code() {
                Some(2) => {
                    let section = table.rsplit('.').next().unwrap_or(table);
                    let named = err.contains(&full_key)
                        || err.contains(&format!("{key} = {value}"))
                        || err.contains(&format!("{section}.{key}"));
                    assert!(
                        named,
                        "{full_key} = {value}: refused without naming it: {err}"
                    );
                    refused += 1;
                }
                Some(0) => accepted
                    .entry(x)
                    .or_default()
                    .push((*at, full_key, key.clone(), value)),
                other => panic!("{full_key} = {value}: config check exited {other:?}: {err}"),
            }
        }
    }
    // OR a run with it stops cleanly (a long one on SIGINT). What `config check` accepts is
    // run together, per extreme (values that clash, apart); the run's length, which would hide
    // the others, on its own.
    let mut runs = 0;
    let total: usize = accepted.values().map(Vec::len).sum();
    for cases in accepted.values() {
        let (alone, together): (Vec<Case>, Vec<Case>) = cases
            .iter()
            .cloned()
            .partition(|(_, full, ..)| full == "reader.synthetic.duration_s");
        run_cases(&sb, default, &together, &mut runs);
        for case in alone {
            run_cases(&sb, default, std::slice::from_ref(&case), &mut runs);
        }
    }
    eprintln!(
        "{} numeric keys × {} extremes: {refused} refused by config check naming the key, \
         {total} accepted and run ({runs} runs), each stopped cleanly",
        keys.len(),
        extremes.len(),
    );
}

/// `attitude run` (or `launch`) with `args`, which must end by itself well before the restart budget (10
/// restarts over about a minute) could be spent.
fn run_quickly(sb: &Sandbox, args: &[&str]) -> (Output, Duration) {
    let started = Instant::now();
    let out = sb.run(args, WATCHDOG);
    (out, started.elapsed())
}

#[test]
fn an_input_no_retry_can_fix_stops_the_run_at_once_with_its_own_exit_code_and_no_summary() {
    // GIVEN an earlier recording at the output, and inputs a reader cannot work with: a file
    // that is not MCAP, an empty file, a directory, a serial port that does not exist
    let sb = Sandbox::new("permanent");
    let (_, old) = sb.run_recording(&unpaced_synthetic_run("1"), "old.mcap", WATCHDOG);
    assert_eq!(old.samples.len(), 1000);
    let before = std::fs::read(sb.path("old.mcap")).unwrap();
    std::fs::write(sb.path("garbage.mcap"), b"this is not a recording at all").unwrap();
    std::fs::write(sb.path("empty.mcap"), b"").unwrap();
    std::fs::create_dir(sb.path("dir.mcap")).unwrap();
    for source in [
        vec!["--source", "replay:garbage.mcap"],
        vec!["--source", "replay:empty.mcap"],
        vec!["--source", "replay:dir.mcap"],
        vec!["--source", "mti", "--port", "/nonexistent/ttyUSB9"],
    ] {
        // WHEN a run replays (or reads) it over the earlier recording
        let mut args = vec!["run", "--output", "old.mcap"];
        args.extend(&source);
        let (out, took) = run_quickly(&sb, &args);
        let err = stderr(&out);
        // THEN it stops at once with exit 5, the reader not restarted,
        assert_eq!(out.status.code(), Some(5), "{source:?}: {err}");
        assert!(took < Duration::from_secs(10), "{source:?} took {took:?}");
        assert!(!err.contains("restarting imu-reader"), "{source:?}: {err}");
        // AND prints no summary of the old file, which is left as it was.
        let printed = stdout(&out);
        assert!(!printed.contains("samples "), "{source:?}: {printed}");
        assert!(!printed.contains("read 1000"), "{source:?}: {printed}");
        assert_eq!(std::fs::read(sb.path("old.mcap")).unwrap(), before);
        eprintln!(
            "fault-matrix: run {} | exit 5 after {:.1} s, 0 restarts, no summary | old file \
             untouched",
            source.join(" "),
            took.as_secs_f64()
        );
    }

    // AND `launch` stops at once too, exit 5, rather than run a pipeline without its source.
    let (out, took) = run_quickly(
        &sb,
        &[
            "launch",
            "--source",
            "replay:garbage.mcap",
            "--output",
            "l.mcap",
        ],
    );
    assert_eq!(out.status.code(), Some(5), "{}", stderr(&out));
    assert!(took < Duration::from_secs(10), "launch took {took:?}");

    // AND a replay at full speed that does record over the existing file does not say that
    // nothing was recorded.
    let (_, rec) = sb.run_recording(&unpaced_synthetic_run("1"), "in.mcap", WATCHDOG);
    assert_eq!(rec.samples.len(), 1000);
    let out = sb.run(
        &[
            "run",
            "--source",
            "replay:in.mcap",
            "--speed",
            "max",
            "--output",
            "old.mcap",
        ],
        WATCHDOG,
    );
    assert_success(&out);
    assert!(
        !stderr(&out).contains("nothing was recorded"),
        "{}",
        stderr(&out)
    );
    assert_ne!(std::fs::read(sb.path("old.mcap")).unwrap(), before);
    assert_eq!(sb.read_recording("old.mcap").samples.len(), 1000);
}

/// The children of `parent` that run service `name` (`attitude NAME …`).
fn service_pids(parent: u32, name: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        let Some(after) = stat.rsplit_once(')').map(|(_, a)| a) else {
            continue;
        };
        let ppid: Option<u32> = after.split_whitespace().nth(1).and_then(|p| p.parse().ok());
        if ppid != Some(parent) {
            continue;
        }
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        if cmdline.split(|b| *b == 0).nth(1) == Some(name.as_bytes()) {
            pids.push(pid);
        }
    }
    pids
}

/// Waits until `parent` has one child running `name` other than `not`, and gives its pid.
fn wait_for_service(parent: u32, name: &str, not: Option<u32>) -> u32 {
    let start = Instant::now();
    loop {
        if let [pid] = service_pids(parent, name)[..] {
            if Some(pid) != not {
                return pid;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no new {name} process under {parent}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn kill(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid this test found as a child of its own child.
    unsafe { libc::kill(pid as libc::pid_t, sig) };
}

/// The MCAP files in the sandbox with a checksum of their bytes.
fn recordings(dir: &Path) -> BTreeMap<PathBuf, u64> {
    use std::hash::{Hash, Hasher};
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let path = e.path();
        if path.extension().is_some_and(|x| x == "mcap") {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            std::fs::read(&path).unwrap().hash(&mut h);
            out.insert(path, h.finish());
        }
    }
    out
}

/// One launched session: the logger killed once it records, then the supervisor killed.
fn session_with_a_killed_logger(sb: &Sandbox, extra: &[&str]) {
    let mut args = vec![
        "launch",
        "--rate",
        "500",
        "--duration",
        "60",
        "--output",
        "l.mcap",
    ];
    args.extend(extra);
    let mut launched = sb.spawn(&args);
    let logger = wait_for_service(launched.id(), "logger", None);
    std::thread::sleep(Duration::from_millis(1500));
    kill(logger, libc::SIGKILL);
    wait_for_service(launched.id(), "logger", Some(logger));
    std::thread::sleep(Duration::from_millis(1500));
    let children: Vec<u32> = ["logger", "fuser", "imu-reader"]
        .iter()
        .flat_map(|name| service_pids(launched.id(), name))
        .collect();
    signal(&launched, SIGKILL);
    let _ = wait_status(&mut launched, WATCHDOG);
    // The children stop on their parent's death (SIGTERM), the logger closing its file.
    let start = Instant::now();
    while children.iter().any(|&pid| alive(pid)) {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "children outlived launch"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn alive(pid: u32) -> bool {
    // Zombies count as gone: they have stopped running.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit_once(')')
                .and_then(|(_, a)| a.split_whitespace().next().map(|st| st != "Z"))
        })
        .unwrap_or(false)
}

#[test]
fn a_relaunch_replaces_no_file_of_the_earlier_session_and_its_restarted_logger_records() {
    for overwrite in [true, false] {
        // GIVEN a launch whose logger was killed (a restart file written), then the launch
        // killed too
        let sb = Sandbox::new(&format!("relaunch{overwrite}"));
        std::fs::write(
            sb.path("c.toml"),
            format!("[logger]\noverwrite = {overwrite}\n"),
        )
        .unwrap();
        let config = ["--config", "c.toml"];
        session_with_a_killed_logger(&sb, &config);
        let first = recordings(sb.dir.path());
        assert!(first.contains_key(&sb.path("l.restart1.mcap")), "{first:?}");
        if !overwrite {
            // (The main file is refused at start: it was taken away, as after a download.)
            std::fs::rename(sb.path("l.mcap"), sb.path("first.mcap")).unwrap();
        }
        let first = recordings(sb.dir.path());

        // WHEN the pipeline is launched again and its logger killed again
        session_with_a_killed_logger(&sb, &config);

        // THEN every file of the first session is still there, byte for byte (but the main
        // file, which overwrite = true replaces by design),
        let second = recordings(sb.dir.path());
        for (path, sum) in &first {
            if overwrite && path == &sb.path("l.mcap") {
                continue;
            }
            assert_eq!(second.get(path), Some(sum), "{} changed", path.display());
        }
        // AND the second session's restarted logger recorded into a file of its own,
        let new: Vec<&PathBuf> = second.keys().filter(|p| !first.contains_key(*p)).collect();
        assert!(new.contains(&&sb.path("l.restart2.mcap")), "{new:?}");
        // AND every file of both sessions reads back undamaged with its samples, and those
        // that start where the filter did (not a restart's continuation) verify bit for bit.
        for path in second.keys() {
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            let rec = sb.read_recording(&name);
            assert!(rec.damage.is_empty(), "{name}: {:?}", rec.damage);
            assert!(!rec.samples.is_empty(), "{name} holds no sample");
            assert_success(&sb.run(&["summary", &name], WATCHDOG));
            let from_the_start = rec
                .attitudes
                .first()
                .is_some_and(|a| a.status.contains(shared::AttitudeStatus::INITIALISED));
            if from_the_start {
                assert_success(&sb.run(&["verify", &name], WATCHDOG));
            }
        }
        eprintln!(
            "fault-matrix: relaunch (overwrite = {overwrite}), logger killed in both sessions | \
             files of the first session replaced 0 of {} | second session's restart in \
             l.restart2.mcap",
            first.len() - usize::from(overwrite)
        );
    }
}

#[test]
fn status_shows_a_service_stopped_with_sigstop_stale_though_its_pid_lives() {
    // GIVEN a pipeline started by hand
    let sb = Sandbox::new("sigstop");
    let mut logger = sb.spawn(&["logger", "--output", "s.mcap"]);
    let mut fuser = sb.spawn(&["fuser", "--wait-for-subscribers", "1"]);
    let mut reader = sb.spawn(&[
        "imu-reader",
        "--rate",
        "200",
        "--duration",
        "60",
        "--wait-for-subscribers",
        "2",
    ]);
    let all_up = |s: &serde_json::Value| {
        ["imu-reader", "fuser", "logger"]
            .iter()
            .all(|n| crate::status::row(s, n)["state"] == "up")
    };
    crate::status::wait_for_status(&sb, WATCHDOG, all_up);
    // WHEN its logger is stopped with SIGSTOP
    signal(&logger, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(500));
    // THEN status shows it stale (its node and pid alive), the others up
    let status = crate::status::status_json(&sb, &[]);
    let row = crate::status::row(&status, "logger");
    assert_eq!(row["state"], "stale", "{status:#}");
    assert_eq!(row["node"], "alive", "{status:#}");
    assert_eq!(
        crate::status::row(&status, "fuser")["state"],
        "up",
        "{status:#}"
    );
    // AND up again once it continues.
    signal(&logger, libc::SIGCONT);
    crate::status::wait_for_status(&sb, WATCHDOG, all_up);
    for child in [&mut reader, &mut fuser, &mut logger] {
        signal(child, SIGTERM);
        let _ = wait_status(child, WATCHDOG);
    }
}
