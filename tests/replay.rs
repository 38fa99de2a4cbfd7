//! `--source replay:FILE`: a recording's samples through the live pipeline again.

use crate::util::*;
use recording::reader::{read_recording, Recording};
use shared::ImuSample;
use std::time::Duration;

const WATCHDOG: Duration = Duration::from_secs(90);

/// A sample without what the replaying reader stamps anew on this host: its arrival time and
/// the measurement time fitted from it (and whether that fit had converged).
fn comparable_sample(s: &ImuSample) -> ImuSample {
    ImuSample {
        t_host_ns: 0,
        t_host_measured_ns: 0,
        flags: s.flags.difference(shared::SampleFlags::TIME_UNSYNCED),
        ..*s
    }
}

/// A recording of the synthetic pipeline at 1 kHz for `duration`, nothing dropped.
fn record(sb: &Sandbox, output: &str, duration: &str) -> Recording {
    sb.run_recording(&unpaced_synthetic_run(duration), output, WATCHDOG)
        .1
}

/// `input` replayed through the pipeline into `output`: the new recording, and stderr.
fn replay(sb: &Sandbox, input: &str, output: &str, extra: &[&str]) -> (Recording, String) {
    let source = format!("replay:{}", sb.path(input).display());
    let mut args = vec!["run", "--source", &source];
    args.extend_from_slice(extra);
    let (out, rec) = sb.run_recording(&args, output, WATCHDOG);
    (rec, String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn a_replay_at_max_speed_reproduces_the_recording_bit_for_bit() {
    // GIVEN a recording of the pipeline.
    let sb = Sandbox::new("replaymax");
    let original = record(&sb, "a.mcap", "3");
    assert_eq!(original.attitudes.len(), 3000);
    // WHEN it is replayed at max speed (flow control follows: nothing may be lost).
    let (again, _) = replay(&sb, "a.mcap", "b.mcap", &["--speed", "max"]);
    // THEN the samples and the attitudes are the same, bit for bit, seq for seq.
    assert!(again.complete, "{:?}", again.note);
    assert_eq!(again.samples.len(), original.samples.len());
    for (a, b) in original.samples.iter().zip(&again.samples) {
        assert_eq!(comparable_sample(a), comparable_sample(b));
    }
    assert_eq!(again.attitudes.len(), original.attitudes.len());
    for (a, b) in original.attitudes.iter().zip(&again.attitudes) {
        assert!(same_attitude(a, b), "first mismatch at seq {}", a.seq);
    }
    // AND `verify` says the replayed recording reproduces, and names the first mismatch with
    // a changed parameter.
    let out = sb.run(&["verify", "b.mcap"], WATCHDOG);
    assert_success(&out);
    let out = sb.run(
        &["verify", "b.mcap", "-P", "keel.initial_bias_sigma=0.2"],
        WATCHDOG,
    );
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        format!("{stdout}{stderr}").contains("seq 0"),
        "{stdout}{stderr}"
    );
    // AND the new recording says what it replayed.
    let reader = &again.metadata["imu-reader"];
    assert_eq!(reader["source"], "replay");
    assert_eq!(reader["replay.speed"], "max");
    assert_eq!(again.metadata["fuser"], original.metadata["fuser"]);
}

#[test]
fn a_window_of_a_recording_replays_at_a_finite_speed() {
    // GIVEN a 3 s recording at 1 kHz.
    let sb = Sandbox::new("replaywin");
    let original = record(&sb, "a.mcap", "3");
    let t0 = original.samples[0].t_device_ns;
    // WHEN 0.5 s .. 1.5 s of it is replayed at 4× real time.
    let (again, _) = replay(
        &sb,
        "a.mcap",
        "w.mcap",
        &["--speed", "4", "--start", "500ms", "--end", "1.5s"],
    );
    // THEN exactly the samples of that window come out, with their device times.
    let expected: Vec<_> = original
        .samples
        .iter()
        .filter(|s| s.t_device_ns >= t0 + 500_000_000 && s.t_device_ns < t0 + 1_500_000_000)
        .map(comparable_sample)
        .collect();
    assert_eq!(expected.len(), 1000);
    let got: Vec<_> = again
        .samples
        .iter()
        .map(|s| ImuSample {
            seq: s.seq + expected[0].seq,
            ..comparable_sample(s)
        })
        .collect();
    assert_eq!(got, expected);
    assert_eq!(again.attitudes.len(), 1000);
    assert_eq!(again.metadata["imu-reader"]["replay.speed"], "4");
}

#[test]
fn a_recording_cut_by_sigkill_replays_up_to_its_last_complete_chunk() {
    // GIVEN a recording whose logger was killed mid-run.
    let sb = Sandbox::new("replaykill");
    record_then_sigkill_logger(&sb, "k.mcap", Duration::from_millis(3500));
    let killed = sb.read_recording("k.mcap");
    assert!(!killed.complete);
    assert!(killed.samples.len() >= 1000, "{}", killed.samples.len());
    // WHEN it is replayed.
    let (again, stderr) = replay(&sb, "k.mcap", "r.mcap", &["--speed", "max"]);
    // THEN every recovered sample is replayed and its attitude reproduced bit for bit,
    let first_attitude = killed.attitudes[0].seq;
    assert_eq!(again.samples.len(), killed.samples.len());
    let replayed: Vec<_> = again
        .attitudes
        .iter()
        .filter(|a| a.seq >= first_attitude)
        .collect();
    assert_eq!(first_attitude, 0, "the fuser saw the stream from its start");
    for (a, b) in killed.attitudes.iter().zip(&replayed) {
        assert!(same_attitude(a, b), "first mismatch at seq {}", a.seq);
    }
    // AND the user is told how much was recovered.
    assert!(stderr.contains("Recovered"), "{stderr}");
    assert!(again.metadata["imu-reader"].contains_key("replay.recovered"));
    // AND both the cut recording and its replay verify.
    for file in ["k.mcap", "r.mcap"] {
        assert_success(&sb.run(&["verify", file], WATCHDOG));
    }
}

#[test]
fn bad_replay_inputs_are_refused_with_their_reason() {
    let sb = Sandbox::new("replaybad");
    std::fs::write(sb.path("junk.mcap"), b"not an mcap file at all").unwrap();
    let junk = format!("replay:{}", sb.path("junk.mcap").display());
    let missing = format!("replay:{}", sb.path("missing.mcap").display());
    for (source, reason) in [
        (junk.as_str(), "MCAP"),
        (missing.as_str(), "missing.mcap"),
        ("replay", "needs a recording"),
    ] {
        let out = sb.run(&["run", "--source", source, "--output", "o.mcap"], WATCHDOG);
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(reason), "{source}: {stderr}");
    }
    // A replay may not overwrite its own input.
    let _ = record(&sb, "in.mcap", "0.2");
    let own = format!("replay:{}", sb.path("in.mcap").display());
    let out = sb.run(&["run", "--source", &own, "--output", "in.mcap"], WATCHDOG);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("also the recording's output"));
    assert!(sb.read_recording("in.mcap").complete);
}

fn assert_parts_continue_each_other(sb: &Sandbox, stem: &str) -> usize {
    let parts = recording::split::existing_parts(&sb.path(&format!("{stem}.mcap")));
    let mut next_sample = 0;
    let mut next_attitude = 0;
    for path in &parts {
        let part = read_recording(path).expect("read part");
        assert!(part.complete, "{}: {:?}", path.display(), part.note);
        for name in ["session", "imu-reader", "fuser"] {
            assert!(
                part.metadata.contains_key(name),
                "{} lacks the {name} metadata",
                path.display()
            );
        }
        for s in &part.samples {
            assert_eq!(s.seq, next_sample, "{}", path.display());
            next_sample += 1;
        }
        for a in &part.attitudes {
            assert_eq!(a.seq, next_attitude, "{}", path.display());
            next_attitude += 1;
        }
    }
    assert_eq!(next_sample, 3000);
    assert_eq!(next_attitude, 3000);
    parts.len()
}

#[test]
fn a_recording_split_by_time_continues_seq_across_its_parts() {
    let sb = Sandbox::new("splittime");
    let mut args = synthetic_run("3");
    args.extend(["--output", "t.mcap", "--split-duration", "1s"]);
    let out = sb.run(&args, WATCHDOG);
    assert_success(&out);
    assert!(!sb.path("t.mcap").exists());
    let parts = assert_parts_continue_each_other(&sb, "t");
    assert!((3..=5).contains(&parts), "{parts} parts");
    // The offline tools take the parts by the configured name.
    let out = sb.run(&["verify", "t.mcap"], WATCHDOG);
    assert_success(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("3000 of 3000"));
}

#[test]
fn a_recording_split_by_size_continues_seq_across_its_parts() {
    let sb = Sandbox::new("splitsize");
    let mut args = unpaced_synthetic_run("3");
    args.extend([
        "--output",
        "z.mcap",
        "--chunk-size",
        "65536",
        "--split-size",
        "64K",
    ]);
    // Twice: the second, shorter, recording must not leave the first one's extra parts.
    assert_success(&sb.run(&args, WATCHDOG));
    let parts = assert_parts_continue_each_other(&sb, "z");
    assert!(parts >= 5, "{parts} parts");
    let stale = recording::split::part_path(&sb.path("z.mcap"), parts as u32);
    std::fs::write(&stale, b"an extra part of an older, longer recording").unwrap();
    assert_success(&sb.run(&args, WATCHDOG));
    assert_parts_continue_each_other(&sb, "z");
}
