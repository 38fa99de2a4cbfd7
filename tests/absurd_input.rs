//! Absurd values from outside (a sensor fault, a corrupt file) are rejected and counted; they
//! never wreck the filter for the rest of the file.

use crate::util::*;
use shared::AttitudeStatus;
use std::time::Duration;

const WATCHDOG: Duration = Duration::from_secs(120);

#[test]
fn ten_samples_with_an_absurd_gyro_are_rejected_and_the_estimate_stays_right() {
    // GIVEN 4 s of paper-sim2 motion at 200 Hz, as CSV, with ten samples whose gyro reads
    // 1e30 rad/s (what once left the state at a pitch of 6.4e26° to the end of the file),
    let sb = Sandbox::new("absurd");
    let mut args = unpaced_synthetic_run("4");
    args[2] = "200";
    let (_, _) = sb.run_recording(&args, "s.mcap", WATCHDOG);
    assert_success(&sb.run(&["export", "s.mcap", "-o", "e.csv"], WATCHDOG));
    let text = std::fs::read_to_string(sb.path("e.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let gyro: Vec<usize> = ["gyr_x", "gyr_y", "gyr_z"]
        .iter()
        .map(|c| header.iter().position(|h| h == c).unwrap())
        .collect();
    for line in &mut lines[1 + 300..1 + 310] {
        let mut fields: Vec<String> = line.split(',').map(str::to_owned).collect();
        for &i in &gyro {
            fields[i] = "1e30".to_owned();
        }
        *line = fields.join(",");
    }
    std::fs::write(sb.path("bad.csv"), lines.join("\n") + "\n").unwrap();
    // WHEN it is fused,
    assert_success(&sb.run(&["fuse", "bad.csv", "-o", "f.mcap"], WATCHDOG));
    let rec = sb.read_recording("f.mcap");
    assert_eq!(rec.attitudes.len(), 800);
    // THEN exactly those ten are flagged as rejected,
    for (i, a) in rec.attitudes.iter().enumerate() {
        let rejected = a.status.contains(AttitudeStatus::REJECTED_INPUT);
        assert_eq!(rejected, (300..310).contains(&i), "sample {i}");
        assert!(a.q.iter().all(|v| v.is_finite()), "sample {i}");
    }
    // AND the inclination after them is as right as before (within a few degrees of truth).
    for (a, s) in rec.attitudes.iter().zip(&rec.samples).skip(310) {
        let truth = shared::frames::rpy_from_quat(s.reference_q);
        for (estimate, truth) in a.rpy_rad.iter().zip(truth).take(2) {
            let err = (estimate - truth).abs().to_degrees();
            assert!(err < 5.0, "seq {}: error {err:.2}°", a.seq);
        }
    }
}
