//! Zenoh's TLS transport end to end (`--features tls`): docs/off-the-vehicle.md's configuration (mutual
//! TLS and the vehicle's access control) with certificates made here, a vehicle whose bridge
//! connects to a ground router over `tls/127.0.0.1:PORT`, a ground logger and a remote status
//! through that router, and an impostor whose certificate no CA of ours signed, who gets
//! nothing.

use crate::util::*;
use rcgen::{
    BasicConstraints, Certificate, CertificateParams, DistinguishedName, DnType, IsCa, KeyPair,
    KeyUsagePurpose,
};
use std::path::Path;
use std::time::Duration;

/// A certificate authority: signs the certificates of the vehicle and the ground station.
struct Ca {
    cert: Certificate,
    key: KeyPair,
}

impl Ca {
    fn new(name: &str) -> Self {
        let key = KeyPair::generate().expect("a CA key");
        let mut params = CertificateParams::new(Vec::<String>::new()).expect("CA parameters");
        params.distinguished_name = DistinguishedName::new();
        params.distinguished_name.push(DnType::CommonName, name);
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::CrlSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        let cert = params.self_signed(&key).expect("the CA's certificate");
        Self { cert, key }
    }

    /// Writes `DIR/NAME-cert.pem` and `DIR/NAME-key.pem`: a certificate whose common name is
    /// `common_name` (what access control matches) and whose subject alternative names are
    /// 127.0.0.1 and localhost (what a client checks when it connects to that address).
    fn issue(&self, dir: &Path, name: &str, common_name: &str) {
        let key = KeyPair::generate().expect("a key");
        let mut params =
            CertificateParams::new(vec!["127.0.0.1".to_owned(), "localhost".to_owned()])
                .expect("parameters");
        params.distinguished_name = DistinguishedName::new();
        params
            .distinguished_name
            .push(DnType::CommonName, common_name);
        let cert = params
            .signed_by(&key, &self.cert, &self.key)
            .expect("a signed certificate");
        std::fs::write(dir.join(format!("{name}-cert.pem")), cert.pem()).expect("write cert");
        std::fs::write(dir.join(format!("{name}-key.pem")), key.serialize_pem())
            .expect("write key");
    }

    fn write(&self, path: &Path) {
        std::fs::write(path, self.cert.pem()).expect("write the CA");
    }
}

/// docs/off-the-vehicle.md's Zenoh configuration (its first json5 block), with its files in `dir`.
fn documented_vehicle_config(dir: &Path) -> String {
    let doc = include_str!("../../docs/off-the-vehicle.md");
    let start = doc
        .find("```json5\n")
        .expect("a json5 block in docs/off-the-vehicle.md")
        + "```json5\n".len();
    let len = doc[start..].find("```").expect("its end");
    let block = &doc[start..start + len];
    let d = dir.display();
    for file in ["/etc/attitude/ca.pem", "/etc/attitude/quad1-key.pem"] {
        assert!(block.contains(file), "the documented example names {file}");
    }
    block.replace("/etc/attitude/", &format!("{d}/"))
}

/// The ground station's: the same `tls` section with its own certificate, as docs/off-the-vehicle.md says.
fn ground_config(dir: &Path, ca: &str, name: &str) -> String {
    let d = dir.display();
    format!(
        "{{ transport: {{ link: {{ tls: {{\n\
           root_ca_certificate: \"{d}/{ca}\",\n\
           enable_mtls: true,\n\
           listen_private_key: \"{d}/{name}-key.pem\",\n\
           listen_certificate: \"{d}/{name}-cert.pem\",\n\
           connect_private_key: \"{d}/{name}-key.pem\",\n\
           connect_certificate: \"{d}/{name}-cert.pem\",\n\
           verify_name_on_connect: true,\n\
         }} }} }} }}\n"
    )
}

#[test]
fn a_vehicle_is_recorded_on_the_ground_over_mutual_tls_and_an_impostor_gets_nothing() {
    let sb = Sandbox::new("tls");
    let dir = sb.dir.path();
    let ca = Ca::new("attitude test CA");
    ca.write(&sb.path("ca.pem"));
    ca.issue(dir, "quad1", "quad1");
    ca.issue(dir, "ground", "ground-station");
    // Right names, wrong signer.
    let rogue = Ca::new("attitude test CA");
    rogue.issue(dir, "impostor", "ground-station");

    sb.write("quad1.json5", &documented_vehicle_config(dir));
    sb.write("ground.json5", &ground_config(dir, "ca.pem", "ground"));
    // The impostor trusts the real CA (so it would accept the router) but shows its own cert.
    sb.write("impostor.json5", &ground_config(dir, "ca.pem", "impostor"));
    // With a Zenoh file of their own, our tools leave scouting to it: here, endpoints only.
    sb.write(
        "ground.toml",
        "[bridge.zenoh]\nmulticast_scouting = false\n",
    );

    let router = format!("tls/127.0.0.1:{}", free_tcp_port());
    let router_proc = start_router(
        &sb,
        &router,
        &["--config", "ground.toml", "--zenoh-config", "ground.json5"],
    );
    let logger = |config: &str, output: &str| {
        sb.spawn_bridge(&[
            "logger",
            "--config",
            "ground.toml",
            "--zenoh-config",
            config,
            "--vehicle",
            "quad1",
            "--connect",
            &router,
            "-o",
            output,
        ])
    };
    let (ground, lines) = logger("ground.json5", "ground.mcap");
    wait_for_line(&lines, "subscribed to attitude/", WATCHDOG);
    drain(lines);
    // Its connection is refused, so it never subscribes; it still closes its file at SIGTERM.
    let (impostor, lines) = logger("impostor.json5", "impostor.mcap");
    drain(lines);

    sb.write(
        "v.toml",
        &format!(
            "[pipeline]\nprefix = \"{}\"\n[bridge]\nvehicle = \"quad1\"\n\
             [bridge.foxglove]\nenabled = false\n[bridge.zenoh]\nmode = \"client\"\n\
             connect = [\"{router}\"]\nconfig_file = \"quad1.json5\"\n\
             multicast_scouting = false\n\
             [bridge.zenoh.rates]\nattitude = \"full\"\nimu = \"full\"\n",
            sb.prefix
        ),
    );
    let run = sb.spawn_attitude(&run_args("v.toml", "5", "vehicle.mcap"));
    std::thread::sleep(Duration::from_secs(3));
    let status = |config: &str| {
        sb.attitude(&[
            "status",
            "--config",
            "ground.toml",
            "--zenoh-config",
            config,
            "--remote",
            &router,
            "--vehicle",
            "quad1",
            "--timeout",
            "2",
        ])
    };
    let seen = status("ground.json5");
    let refused = status("impostor.json5");
    assert_success(&wait_output(run, WATCHDOG));
    std::thread::sleep(Duration::from_millis(1000));
    stop(ground, WATCHDOG);
    stop(impostor, WATCHDOG);
    stop(router_proc, WATCHDOG);

    assert_success(&seen);
    let text = String::from_utf8_lossy(&seen.stdout);
    assert!(text.contains("vehicle      quad1"), "{text}");
    eprintln!(
        "[impostor's status] {}",
        String::from_utf8_lossy(&refused.stderr)
    );
    assert!(
        !refused.status.success(),
        "the impostor is refused: {}",
        String::from_utf8_lossy(&refused.stdout)
    );
    assert!(
        !String::from_utf8_lossy(&refused.stdout).contains("quad1"),
        "and learns nothing"
    );

    let vehicle = sb.read_recording("vehicle.mcap");
    let ground = sb.read_recording("ground.mcap");
    assert!(
        vehicle.attitudes.len() >= 4900,
        "{}",
        vehicle.attitudes.len()
    );
    assert!(ground.complete);
    // What arrived is what the vehicle recorded. All of it, unless the machine is loaded (the
    // other tests in parallel) and the bridge, at nice 10, drops rather than wait; then the
    // ground counts the gap (at full rates, in the attitudes' own seq).
    let recorded: std::collections::BTreeMap<u64, shared::Attitude> =
        vehicle.attitudes.iter().map(|a| (a.seq, *a)).collect();
    assert!(
        ground
            .attitudes
            .iter()
            .all(|a| recorded.get(&a.seq) == Some(a)),
        "every attitude that arrived over TLS is the vehicle's"
    );
    let (got, sent) = (ground.attitudes.len(), vehicle.attitudes.len());
    assert!(got * 100 >= sent * 95, "{got} of {sent} attitudes arrived");
    assert_eq!(
        ground.attitudes.last().map(|a| a.seq),
        vehicle.attitudes.last().map(|a| a.seq)
    );
    let link = &ground.metadata["zenoh"];
    assert_eq!(
        link["attitude_seq_gaps"] == "0",
        got == sent,
        "a loss is a counted gap: {link:?}"
    );
    assert_eq!(ground.metadata["session"]["vehicle"], "quad1");
    assert!(ground.metadata.contains_key("fuser"));

    let nothing = sb.read_recording("impostor.mcap");
    assert!(nothing.complete, "the impostor's file is closed properly");
    assert!(nothing.attitudes.is_empty() && nothing.samples.is_empty());
    assert_eq!(nothing.metadata["zenoh"]["attitude_received"], "0");
}
