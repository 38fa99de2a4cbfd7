//! The offline tools on real recordings: `fuse`, `verify`, `eval`, `plot`, `import csv`,
//! `export`, and what they do with bad files.

use crate::util::*;
use recording::estimate::has_detail;
use shared::{Attitude, ImuSample};
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

const WATCHDOG: Duration = Duration::from_secs(90);

/// Records 2 s at 1 kHz through the three processes, nothing lost.
fn record(sb: &Sandbox, name: &str, extra: &[&str]) -> PathBuf {
    let mut args = unpaced_synthetic_run("2");
    args.extend(["--output", name]);
    args.extend_from_slice(extra);
    let out = sb.run(&args, WATCHDOG);
    assert_success(&out);
    sb.path(name)
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn read(path: &Path) -> recording::Recording {
    recording::read_recording(path).expect("read recording")
}

/// The same attitudes, host times aside; where only one of two has the filter's internal state
/// (a compact recording holds it at 10 Hz), the fields of the estimate.
fn assert_same_attitudes(a: &[Attitude], b: &[Attitude]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        let (x, y) = if has_detail(x) { (y, x) } else { (x, y) };
        if let Some(d) = attitude_difference(x, y) {
            panic!("seq {}: {} {} vs {}", x.seq, d.field, d.left, d.right);
        }
    }
}

fn sample_bits(s: &ImuSample) -> Vec<u64> {
    let mut v = vec![s.seq, s.t_device_ns, s.t_host_ns, u64::from(s.flags.bits())];
    v.extend(
        s.acc_mps2
            .iter()
            .chain(&s.gyro_radps)
            .chain(&s.reference_q)
            .map(|x| x.to_bits()),
    );
    v
}

#[test]
fn offline_fuse_gives_the_live_bits_and_verify_passes_then_names_a_changed_parameter() {
    // GIVEN a recording of the live pipeline with a non-default parameter.
    let sb = Sandbox::new("fuseverify");
    let live_path = record(&sb, "s.mcap", &["-P", "keel.acc_time_constant_s=2.5"]);
    let live = read(&live_path);
    assert_eq!(live.attitudes.len(), 2000);

    // WHEN it is fused offline (the filter rebuilt from the recorded metadata)
    let out = sb.run(&["fuse", "s.mcap", "-o", "f.mcap"], WATCHDOG);
    assert_success(&out);
    // THEN the attitudes are the live ones bit for bit, and the output is a complete recording.
    let fused = read(&sb.path("f.mcap"));
    assert!(fused.complete);
    assert_same_attitudes(&live.attitudes, &fused.attitudes);
    assert_eq!(fused.samples, live.samples);
    assert_eq!(fused.metadata["fuser"]["keel.acc_time_constant_s"], "2.5");
    assert_eq!(fused.metadata["session"]["tool"], "attitude fuse");

    // AND verify reproduces both the live recording and the offline one.
    for file in ["s.mcap", "f.mcap"] {
        let out = sb.run(&["verify", file], WATCHDOG);
        assert_success(&out);
        let text = stdout(&out);
        assert!(text.contains("2000 of 2000"), "{text}");
        assert!(text.contains("bit for bit"), "{text}");
    }

    // AND with a changed parameter it fails with exit 1, naming the first mismatch.
    let out = sb.run(
        &["verify", "s.mcap", "-P", "keel.initial_bias_sigma=0.2"],
        WATCHDOG,
    );
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("first mismatch at seq") && err.contains("field") && err.contains("recorded"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn csv_export_import_and_fuse_round_trip_the_samples_and_the_estimate() {
    let sb = Sandbox::new("csvround");
    record(&sb, "s.mcap", &[]);
    let live = read(&sb.path("s.mcap"));

    // Export: one row per sample, input and estimate columns.
    assert_success(&sb.run(&["export", "s.mcap", "-o", "e.csv"], WATCHDOG));
    let text = std::fs::read_to_string(sb.path("e.csv")).unwrap();
    assert_eq!(text.lines().count(), 1 + 2000);
    let header = text.lines().next().unwrap();
    for col in ["t_ns", "gyr_x", "acc_z", "q_w", "est_q_w", "est_roll_deg"] {
        assert!(header.split(',').any(|c| c == col), "{col} not in {header}");
    }

    // Import the export: the same samples, bit for bit.
    assert_success(&sb.run(&["import", "csv", "e.csv", "-o", "i.mcap"], WATCHDOG));
    let imported = read(&sb.path("i.mcap"));
    assert!(imported.complete);
    assert_eq!(imported.samples.len(), live.samples.len());
    for (a, b) in imported.samples.iter().zip(&live.samples) {
        assert_eq!(sample_bits(a), sample_bits(b));
    }
    assert_eq!(imported.attitudes.len(), 2000);

    // Fuse the CSV, to MCAP and to CSV: the live estimate again.
    assert_success(&sb.run(&["fuse", "e.csv", "-o", "g.mcap"], WATCHDOG));
    assert_same_attitudes(&read(&sb.path("g.mcap")).attitudes, &live.attitudes);
    assert_success(&sb.run(&["fuse", "e.csv", "-o", "g.csv"], WATCHDOG));
    let est = recording::csv::read_csv(&sb.path("g.csv")).unwrap();
    assert!(est.samples.is_empty());
    assert_eq!(est.attitudes.len(), 2000);
    for (a, b) in est.attitudes.iter().zip(&live.attitudes) {
        assert_eq!(
            (a.seq, a.t_device_ns, a.status),
            (b.seq, b.t_device_ns, b.status)
        );
        assert_eq!(a.q.map(f64::to_bits), b.q.map(f64::to_bits));
        if has_detail(b) {
            assert_eq!(
                a.gyro_bias_radps.map(f64::to_bits),
                b.gyro_bias_radps.map(f64::to_bits)
            );
        }
    }
    // And the imported recording (no fuser metadata) verifies once the filter is named.
    let out = sb.run(&["verify", "i.mcap"], WATCHDOG);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--filter"), "{}", stderr(&out));
}

#[test]
fn eval_json_parses_and_against_a_second_file_matches_by_device_time() {
    let sb = Sandbox::new("evaljson");
    record(&sb, "s.mcap", &[]);
    let out = sb.run(&["eval", "s.mcap", "--json", "--window", "0.5"], WATCHDOG);
    assert_success(&out);
    let own: serde_json::Value = serde_json::from_str(&stdout(&out)).expect("eval --json");
    assert_eq!(own["compared"], 2000);
    assert_eq!(own["filter"], "keel");
    assert_eq!(own["yaw_meaningful"], false);
    assert_eq!(own["over_time"].as_array().unwrap().len(), 4);
    let incl = own["accuracy"]["filter"]["inclination"]["rmse_deg"]
        .as_f64()
        .unwrap();
    assert!(incl > 0.0 && incl < 2.0, "{incl}");
    let acc_only = own["accuracy"]["accelerometer_only"]["inclination"]["rmse_deg"]
        .as_f64()
        .unwrap();
    assert!(incl < acc_only, "{own}");

    // The estimate alone in a CSV, the reference from the recording: the same errors.
    assert_success(&sb.run(&["fuse", "s.mcap", "-o", "est.csv"], WATCHDOG));
    let out = sb.run(
        &["eval", "est.csv", "--against", "s.mcap", "--json"],
        WATCHDOG,
    );
    assert_success(&out);
    let other: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(other["matched_by"], "device_time");
    assert_eq!(other["compared"], 2000);
    let incl2 = other["accuracy"]["filter"]["inclination"]["rmse_deg"]
        .as_f64()
        .unwrap();
    assert!((incl - incl2).abs() < 1e-9, "{incl} vs {incl2}");

    // Without a reference it says where to get one.
    let out = sb.run(&["eval", "est.csv"], WATCHDOG);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--against"), "{}", stderr(&out));
    // The table for people names the inclination and says why yaw is not a figure.
    let out = sb.run(&["eval", "s.mcap"], WATCHDOG);
    assert_success(&out);
    let text = stdout(&out);
    assert!(
        text.contains("inclination") && text.contains("no heading reference"),
        "{text}"
    );
}

fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).expect("png written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    assert!(bytes.len() > 20_000, "suspiciously small PNG");
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

#[test]
fn plot_writes_a_valid_png_for_each_angle() {
    let sb = Sandbox::new("plot");
    record(&sb, "s.mcap", &[]);
    for angle in ["roll", "pitch", "yaw"] {
        let name = format!("{angle}.png");
        let out = sb.run(&["plot", "s.mcap", "-o", &name, "--angle", angle], WATCHDOG);
        assert_success(&out);
        assert_eq!(png_size(&sb.path(&name)), (1400, 900));
    }
    // A CSV without estimate is fused for the plot.
    assert_success(&sb.run(&["export", "s.mcap", "-o", "e.csv"], WATCHDOG));
    let text = std::fs::read_to_string(sb.path("e.csv")).unwrap();
    let inputs_only: String = text
        .lines()
        .map(|l| l.split(',').take(14).collect::<Vec<_>>().join(","))
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(sb.path("in.csv"), inputs_only).unwrap();
    let out = sb.run(&["plot", "in.csv", "-o", "in.png"], WATCHDOG);
    assert_success(&out);
    assert!(
        stderr(&out).contains("holds no estimate"),
        "{}",
        stderr(&out)
    );
    assert_eq!(png_size(&sb.path("in.png")), (1400, 900));
}

#[test]
fn a_recording_of_a_sigkilled_logger_verifies_up_to_its_last_chunk_and_says_what_was_recovered() {
    // GIVEN the three services in real time at 1 kHz, and the logger killed after about 2.5 s.
    let sb = Sandbox::new("killverify");
    record_then_sigkill_logger(&sb, "k.mcap", Duration::from_millis(3000));
    let rec = read(&sb.path("k.mcap"));
    assert!(!rec.complete);
    assert!(
        rec.attitudes.len() >= 500,
        "{} attitudes",
        rec.attitudes.len()
    );

    // WHEN it is verified THEN every recovered attitude is reproduced and the loss is told.
    let out = sb.run(&["verify", "k.mcap"], WATCHDOG);
    assert_success(&out);
    let text = stdout(&out);
    assert!(text.contains("not closed properly"), "{text}");
    assert!(
        text.contains("recovered") && text.contains("bytes"),
        "{text}"
    );
    assert!(text.contains("bit for bit"), "{text}");
}

/// Runs `args` and checks for a clean failure: exit 1, an `error:` line containing `needle`,
/// no panic.
fn assert_clean_failure(sb: &Sandbox, args: &[&str], needle: &str) {
    let out = sb.run(args, WATCHDOG);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    assert!(
        err.contains("error:") && err.contains(needle),
        "{args:?}: {err}"
    );
}

#[test]
fn bad_files_give_a_clear_error_and_exit_code_1_never_a_panic() {
    let sb = Sandbox::new("badfiles");
    std::fs::write(sb.path("junk.mcap"), "certainly not an MCAP file").unwrap();
    std::fs::write(sb.path("empty.mcap"), "").unwrap();
    std::fs::write(sb.path("empty.csv"), "").unwrap();
    std::fs::write(
        sb.path("misnamed.csv"),
        "time,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z\n0,0,0,0,0,0,9.8\n",
    )
    .unwrap();
    std::fs::write(
        sb.path("gyro.csv"),
        "t_s,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z\n0,0,0,0,0,0,9.8\n",
    )
    .unwrap();
    std::fs::write(
        sb.path("badnum.csv"),
        "t_s,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z\n0,0,0,0,0,0,9.8\n0.01,0,x1,0,0,0,9.8\n",
    )
    .unwrap();
    // A recording cut inside its header (a logger killed at once).
    let good = record(&sb, "s.mcap", &[]);
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(sb.path("cut.mcap"), &bytes[..40]).unwrap();
    write_foreign_schema(&sb.path("foreign.mcap"));

    for cmd in ["verify", "eval"] {
        assert_clean_failure(&sb, &[cmd, "junk.mcap"], "not an MCAP file");
        assert_clean_failure(&sb, &[cmd, "empty.mcap"], "empty");
        assert_clean_failure(&sb, &[cmd, "cut.mcap"], "no recorded attitudes");
        assert_clean_failure(&sb, &[cmd, "foreign.mcap"], "unknown/msg/Thing");
        assert_clean_failure(&sb, &[cmd, "nope.mcap"], "nope.mcap");
        // A name that says no format is a wrong command line: bad usage, exit 2.
        let out = sb.run(&[cmd, "session.bin"], WATCHDOG);
        assert_eq!(out.status.code(), Some(2), "{cmd}: {}", stderr(&out));
        assert!(stderr(&out).contains(".mcap or .csv"), "{}", stderr(&out));
    }
    for (file, needle) in [
        ("empty.csv", "empty"),
        ("misnamed.csv", "`t_s` or `t_ns`"),
        ("gyro.csv", "`gyr_x`"),
        ("badnum.csv", "line 3, column gyr_y"),
    ] {
        assert_clean_failure(&sb, &["fuse", file, "-o", "o.mcap"], needle);
        assert_clean_failure(&sb, &["import", "csv", file, "-o", "o.mcap"], needle);
        assert_clean_failure(&sb, &["plot", file, "-o", "o.png"], needle);
    }
    assert_clean_failure(
        &sb,
        &["fuse", "junk.mcap", "-o", "o.csv"],
        "not an MCAP file",
    );
    assert_clean_failure(
        &sb,
        &["export", "cut.mcap", "-o", "o.csv"],
        "no IMU samples",
    );
    assert_clean_failure(&sb, &["fuse", "s.mcap", "-o", "s.mcap"], "is the input");
    // A bad option value (an output name that says no format too) is a usage error: exit 2.
    let out = sb.run(&["fuse", "s.mcap", "-o", "o.txt"], WATCHDOG);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains(".mcap or .csv"), "{}", stderr(&out));
    let out = sb.run(&["eval", "s.mcap", "--window", "0"], WATCHDOG);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--window"), "{}", stderr(&out));
}

/// An MCAP file whose `/imu/sample` topic has a schema the project does not know.
fn write_foreign_schema(path: &Path) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().create(file).unwrap();
    let schema = w
        .add_schema("unknown/msg/Thing", "ros2msg", b"int32 x")
        .unwrap();
    let channel = w
        .add_channel(schema, "/imu/sample", "cdr", &Default::default())
        .unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        },
        &[0, 1, 0, 0, 1, 0, 0, 0],
    )
    .unwrap();
    w.finish().unwrap();
}

/// A recording as the logger would leave it: every sample in `recorded`, and the attitudes the
/// filter computed from the samples in `fused` (what the live fuser saw), with the fuser's
/// metadata.
fn write_recording(path: &Path, recorded: &[ImuSample], fused: &[ImuSample]) {
    let cfg = fuser::service::Config::default();
    let mut f = cfg.filter.build().unwrap();
    let attitudes = fuser::fuse_offline(f.as_mut(), fused);
    let meta = recording::writer::session_values(&fuser::service::session_json(&cfg));
    let options = recording::RecorderOptions {
        sync_each_chunk: false,
        ..Default::default()
    };
    recording::write_session(path, &options, &[("fuser", meta)], recorded, &attitudes).unwrap();
}

fn synthetic(n: u64) -> Vec<ImuSample> {
    (0..n)
        .map(|k| ImuSample {
            seq: k,
            t_device_ns: k * 10_000_000,
            acc_mps2: [0.3, -0.2, 9.7],
            gyro_radps: [0.01 * (k as f64).sin(), 0.02, -0.01],
            flags: shared::SampleFlags::ACC | shared::SampleFlags::GYRO,
            ..ImuSample::default()
        })
        .collect()
}

#[test]
fn verify_feeds_the_filter_only_the_samples_the_live_fuser_saw() {
    // GIVEN a fuser that lost samples 5..8 (live flow): all samples recorded, attitudes not.
    let sb = Sandbox::new("lossyfuser");
    let all = synthetic(20);
    let seen: Vec<ImuSample> = all
        .iter()
        .filter(|s| !(5..8).contains(&s.seq))
        .copied()
        .collect();
    write_recording(&sb.path("lossy.mcap"), &all, &seen);
    // THEN verify reproduces it (feeding every sample would not).
    let out = sb.run(&["verify", "lossy.mcap"], WATCHDOG);
    assert_success(&out);
    assert!(stdout(&out).contains("17 of 17"), "{}", stdout(&out));
    // AND a filter fed every sample (offline fuse) differs after the loss, and verifies too.
    assert_success(&sb.run(&["fuse", "lossy.mcap", "-o", "all.mcap"], WATCHDOG));
    let (lossy, every) = (read(&sb.path("lossy.mcap")), read(&sb.path("all.mcap")));
    let at = |r: &recording::Recording, seq| r.attitudes.iter().find(|a| a.seq == seq).map(|a| a.q);
    assert_eq!(at(&lossy, 4), at(&every, 4));
    assert_ne!(at(&lossy, 8), at(&every, 8));
    let out = sb.run(&["verify", "all.mcap"], WATCHDOG);
    assert_success(&out);
    assert!(stdout(&out).contains("20 of 20"), "{}", stdout(&out));
}

#[test]
fn verify_of_a_closed_recording_missing_a_fused_sample_says_where_it_cannot_go_on() {
    let sb = Sandbox::new("missingsample");
    let all = synthetic(20);
    let recorded: Vec<ImuSample> = all.iter().filter(|s| s.seq != 12).copied().collect();
    write_recording(&sb.path("hole.mcap"), &recorded, &all);
    let out = sb.run(&["verify", "hole.mcap"], WATCHDOG);
    assert_eq!(out.status.code(), Some(1), "{}", stdout(&out));
    let err = stderr(&out);
    assert!(err.contains("cannot verify past seq 12"), "{err}");
    assert!(
        stdout(&out).contains("compared     12 of 20"),
        "{}",
        stdout(&out)
    );
}

/// Runs `fuse input -o output` (with `--phased` when asked) and returns its stderr.
fn fuse(sb: &Sandbox, input: &str, output: &str, phased: bool) -> String {
    let mut args = vec!["fuse", input, "-o", output];
    if phased {
        args.push("--phased");
    }
    let out = sb.run(&args, WATCHDOG);
    assert_success(&out);
    stderr(&out)
}

#[test]
fn streamed_fuse_writes_the_bytes_of_the_phased_one_with_gaps_and_a_truncated_tail() {
    // GIVEN a recording with gaps, in many small chunks (many batches through the pipeline),
    // whose fuser ran with a non-default parameter
    let sb = Sandbox::new("streamedfuse");
    let samples: Vec<ImuSample> = synthetic(3000)
        .into_iter()
        .filter(|s| !(500..520).contains(&s.seq) && !(2000..2003).contains(&s.seq))
        .collect();
    let mut cfg = fuser::service::Config::default();
    cfg.filter.paper.acc_noise_var = 0.05;
    let mut f = cfg.filter.build().unwrap();
    let attitudes = fuser::fuse_offline(f.as_mut(), &samples);
    let meta = recording::writer::session_values(&fuser::service::session_json(&cfg));
    let options = recording::RecorderOptions {
        sync_each_chunk: false,
        chunk_size_bytes: 16 << 10,
        ..Default::default()
    };
    let full = sb.path("full.mcap");
    recording::write_session(&full, &options, &[("fuser", meta)], &samples, &attitudes).unwrap();
    // AND the same file cut inside a chunk (a logger killed mid-write)
    let bytes = std::fs::read(&full).unwrap();
    std::fs::write(sb.path("cut.mcap"), &bytes[..bytes.len() * 3 / 5]).unwrap();
    std::fs::write(sb.path("old.csv"), "an older output, replaced on success\n").unwrap();

    for input in ["full.mcap", "cut.mcap"] {
        for ext in ["csv", "mcap"] {
            // WHEN it is fused streamed (the default) and phased
            let streamed = format!("{input}.s.{ext}");
            let phased = format!("{input}.p.{ext}");
            let note_s = fuse(&sb, input, &streamed, false);
            let note_p = fuse(&sb, input, &phased, true);
            // THEN both give the same bytes and the same note about the cut
            let (a, b) = (sb.path(&streamed), sb.path(&phased));
            assert!(
                std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
                "{input} → {ext}: streamed and phased outputs differ"
            );
            assert_eq!(note_s, note_p, "{input} → {ext}");
            assert_eq!(input == "cut.mcap", note_s.contains("not closed properly"));
        }
    }
    // AND the filter is the recorded one: the estimates are the recording's, to the bit
    let back = read(&sb.path("full.mcap.s.mcap"));
    assert_same_attitudes(&back.attitudes, &attitudes);
    let cut = read(&sb.path("cut.mcap.s.mcap"));
    assert!(cut.attitudes.len() > 1000 && cut.attitudes.len() < attitudes.len());
    assert_same_attitudes(&cut.attitudes, &attitudes[..cut.attitudes.len()]);
    // AND a CSV input streams to the same bytes too; an existing output is replaced
    assert_success(&sb.run(&["export", "full.mcap", "-o", "in.csv"], WATCHDOG));
    for ext in ["csv", "mcap"] {
        let (streamed, phased) = (format!("old.{ext}"), format!("p.{ext}"));
        fuse(&sb, "in.csv", &streamed, false);
        fuse(&sb, "in.csv", &phased, true);
        assert!(
            std::fs::read(sb.path(&streamed)).unwrap() == std::fs::read(sb.path(&phased)).unwrap(),
            "CSV → {ext}: streamed and phased outputs differ"
        );
    }
    assert_ne!(
        std::fs::read(sb.path("old.csv")).unwrap(),
        b"an older output, replaced on success\n"
    );
}

#[test]
fn a_streamed_fuse_that_fails_halfway_leaves_the_old_output_and_no_partial_file() {
    // GIVEN a recording whose 200th sample message is not valid CDR
    let sb = Sandbox::new("streamedfail");
    let path = sb.path("bad.mcap");
    let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .chunk_size(Some(8 << 10))
        .create(file)
        .unwrap();
    let schema = recording::Channel::ImuSample.schema();
    let sid = w
        .add_schema(schema.name(), "ros2msg", schema.text().as_bytes())
        .unwrap();
    let channel = w
        .add_channel(sid, "/imu/sample", "cdr", &Default::default())
        .unwrap();
    for (i, s) in synthetic(400).iter().enumerate() {
        let good = recording::cdr::encode_imu(s).unwrap().sample;
        let data: &[u8] = if i == 200 { &[0, 1, 0, 0, 7] } else { &good };
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i as u32,
            log_time: s.t_device_ns,
            publish_time: s.t_device_ns,
        };
        w.write_to_known_channel(&header, data).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    std::fs::write(sb.path("keep.csv"), "precious\n").unwrap();
    // WHEN it is fused to an existing file
    assert_clean_failure(
        &sb,
        &["fuse", "bad.mcap", "-o", "keep.csv"],
        "cannot be decoded",
    );
    // THEN the old file is whole and nothing half-written is left beside it
    assert_eq!(std::fs::read(sb.path("keep.csv")).unwrap(), b"precious\n");
    assert!(!sb.path(".keep.csv.partial").exists());
}

#[test]
fn a_config_file_given_to_verify_and_fuse_chooses_the_filter() {
    // GIVEN a recording made with acc_time_constant_s 2.5.
    let sb = Sandbox::new("offconfig");
    record(&sb, "c.mcap", &["-P", "keel.acc_time_constant_s=2.5"]);
    std::fs::write(
        sb.path("same.toml"),
        "[fuser.keel]\nacc_time_constant_s = 2.5\n",
    )
    .unwrap();
    std::fs::write(
        sb.path("other.toml"),
        "[fuser.keel]\nacc_time_constant_s = 3.0\n",
    )
    .unwrap();
    // THEN a config file with the recorded value verifies, and says where the filter came from,
    let out = sb.run(&["verify", "c.mcap", "--config", "same.toml"], WATCHDOG);
    assert_success(&out);
    assert!(stdout(&out).contains("--config file"), "{}", stdout(&out));
    // AND one with another value does not, while an option given on top wins over the file.
    let out = sb.run(&["verify", "c.mcap", "--config", "other.toml"], WATCHDOG);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let out = sb.run(
        &[
            "verify",
            "c.mcap",
            "--config",
            "other.toml",
            "-P",
            "keel.acc_time_constant_s=2.5",
        ],
        WATCHDOG,
    );
    assert_success(&out);
    // AND fuse records the file's filter in its output.
    let out = sb.run(
        &["fuse", "c.mcap", "-o", "f.mcap", "--config", "other.toml"],
        WATCHDOG,
    );
    assert_success(&out);
    let fused = read(&sb.path("f.mcap"));
    assert_eq!(fused.metadata["fuser"]["keel.acc_time_constant_s"], "3.0");
}

#[test]
fn every_filter_recorded_live_is_reproduced_bit_for_bit_by_fuse_and_by_verify() {
    // GIVEN, for every filter, 4 s of the magnetometer scenario at 400 Hz through the three
    // processes (2 s at rest, then turns), nothing lost.
    let sb = Sandbox::new("everyfilter");
    for kind in fuser::filter::FilterKind::ALL {
        let filter = kind.name();
        let live_name = format!("{filter}.mcap");
        let fused_name = format!("{filter}-fused.mcap");
        let out = sb.run(
            &[
                "run",
                "--flow",
                "as-fast-as-possible",
                "--as-fast-as-possible",
                "--profile",
                "mag-turns",
                "--rate",
                "400",
                "--duration",
                "4",
                "--filter",
                filter,
                "--output",
                &live_name,
            ],
            WATCHDOG,
        );
        assert_success(&out);
        let live = read(&sb.path(&live_name));
        assert_eq!(live.attitudes.len(), 1600, "{filter}");
        assert_eq!(live.metadata["fuser"]["filter"], filter);
        // (keel and keel-v1 take their heading from the field the samples carry; the others
        // cannot.)
        assert_eq!(
            fuser::filter::heading_observed(&live.attitudes),
            matches!(
                kind,
                fuser::filter::FilterKind::Keel | fuser::filter::FilterKind::KeelV1
            ),
            "{filter}"
        );

        // WHEN it is fused offline, THEN the attitudes are the live ones bit for bit.
        let out = sb.run(&["fuse", &live_name, "-o", &fused_name], WATCHDOG);
        assert_success(&out);
        let fused = read(&sb.path(&fused_name));
        assert_eq!(fused.metadata["fuser"]["filter"], filter);
        assert_same_attitudes(&live.attitudes, &fused.attitudes);

        // AND verify reproduces both the live recording and the offline one.
        for file in [&live_name, &fused_name] {
            let out = sb.run(&["verify", file], WATCHDOG);
            assert_success(&out);
            let text = stdout(&out);
            assert!(text.contains("1600 of 1600"), "{filter} {file}: {text}");
            assert!(text.contains("bit for bit"), "{filter} {file}: {text}");
        }
    }
}

#[test]
fn eval_scores_only_the_movement_rows_of_a_file_that_has_the_column_as_broad_does() {
    // GIVEN a level, still sensor whose truth is right in the motion phase (movement = 1) and
    // upside down in the rest phases (movement = 0), as a data set may leave its rest phases
    // unscored.
    let sb = Sandbox::new("evalmove");
    let mut csv =
        String::from("t_s,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,q_w,q_x,q_y,q_z,movement\n");
    for k in 0..3000 {
        let moving = (1000..2000).contains(&k);
        let q = if moving { "1,0,0,0" } else { "0,1,0,0" };
        csv += &format!(
            "{},0,0,0,0,0,9.81,{q},{}\n",
            k as f64 / 200.0,
            u8::from(moving)
        );
    }
    std::fs::write(sb.path("m.csv"), csv).unwrap();
    // WHEN it is fused, to an estimate file and to a recording, and evaluated
    assert_success(&sb.run(&["fuse", "m.csv", "-o", "est.csv"], WATCHDOG));
    assert_success(&sb.run(&["fuse", "m.csv", "-o", "f.mcap"], WATCHDOG));
    for args in [
        &["eval", "est.csv", "--against", "m.csv", "--json"][..],
        &["eval", "f.mcap", "--json"][..],
    ] {
        let out = sb.run(args, WATCHDOG);
        assert_success(&out);
        // THEN only the 1000 motion rows are compared, and the estimate is right on them
        // (the recording keeps which rows are scored).
        let e: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
        assert_eq!(e["compared"], 1000, "{args:?}: {e}");
        let incl = e["accuracy"]["filter"]["inclination"]["rmse_deg"]
            .as_f64()
            .unwrap();
        assert!(incl < 0.01, "{args:?}: {incl}");
    }
}
