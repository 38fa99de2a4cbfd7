//! The documentation's relative links: every one in README.md, docs/*.md, TESTING.md and
//! BENCHMARKS.md names a file that exists, and its `#anchor`, if any, a heading of that file
//! (by GitHub's rules for a heading's anchor), so that moving a section cannot leave a link
//! behind.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn documents() -> Vec<PathBuf> {
    let root = root();
    let mut files: Vec<PathBuf> = ["README.md", "TESTING.md", "BENCHMARKS.md"]
        .iter()
        .map(|f| root.join(f))
        .collect();
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/")
        .map(|e| e.expect("a docs/ entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    assert!(!docs.is_empty(), "docs/ has no .md file");
    files.extend(docs);
    files
}

/// The text outside fenced code blocks, line by line (a link in code is not a link).
fn prose_lines(text: &str) -> Vec<&str> {
    let mut fenced = false;
    let mut lines = Vec::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced {
            lines.push(line);
        }
    }
    lines
}

/// A heading's anchor as GitHub makes it: lower case, every character that is not a letter, a
/// digit, `_`, `-` or a space left out, spaces made hyphens; a repeated anchor gets `-1`, `-2`…
fn anchors(text: &str) -> HashSet<String> {
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut out = HashSet::new();
    for line in prose_lines(text) {
        let Some(rest) = line.strip_prefix('#') else {
            continue;
        };
        let heading = rest.trim_start_matches('#');
        if !heading.starts_with(' ') {
            continue;
        }
        let slug: String = heading
            .trim()
            .to_lowercase()
            .chars()
            .filter(|c| c.is_alphanumeric() || matches!(c, '_' | '-' | ' '))
            .map(|c| if c == ' ' { '-' } else { c })
            .collect();
        let n = seen.entry(slug.clone()).or_insert(0);
        out.insert(if *n == 0 {
            slug.clone()
        } else {
            format!("{slug}-{n}")
        });
        *n += 1;
    }
    out
}

/// The targets of the inline links `[text](target)` of one line, without code spans.
fn link_targets(line: &str) -> Vec<String> {
    let mut plain = String::new();
    let mut in_code = false;
    for c in line.chars() {
        if c == '`' {
            in_code = !in_code;
        } else if !in_code {
            plain.push(c);
        }
    }
    let mut targets = Vec::new();
    let mut rest = plain.as_str();
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        match after.find(')') {
            Some(end) => {
                targets.push(after[..end].trim().to_owned());
                rest = &after[end..];
            }
            None => break,
        }
    }
    targets
}

fn is_external(target: &str) -> bool {
    target.contains("://") || target.starts_with("mailto:")
}

/// What is wrong with the relative links of `file`, one line each.
fn broken_links(file: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(file).expect("read the document");
    let dir = file.parent().expect("a document's folder");
    let mut broken = Vec::new();
    for line in prose_lines(&text) {
        for target in link_targets(line) {
            if target.is_empty() || is_external(&target) {
                continue;
            }
            let (path, anchor) = match target.split_once('#') {
                Some((p, a)) => (p, Some(a)),
                None => (target.as_str(), None),
            };
            let linked = if path.is_empty() {
                file.to_path_buf()
            } else {
                dir.join(path)
            };
            if !linked.exists() {
                broken.push(format!("{}: {target}: no such file", file.display()));
                continue;
            }
            let Some(anchor) = anchor else { continue };
            let linked_text = match std::fs::read_to_string(&linked) {
                Ok(t) => t,
                Err(_) => {
                    broken.push(format!(
                        "{}: {target}: an anchor into a folder",
                        file.display()
                    ));
                    continue;
                }
            };
            if !anchors(&linked_text).contains(anchor) {
                broken.push(format!("{}: {target}: no such heading", file.display()));
            }
        }
    }
    broken
}

#[test]
fn every_relative_link_of_the_documentation_resolves() {
    let broken: Vec<String> = documents().iter().flat_map(|f| broken_links(f)).collect();
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn the_readme_fits_on_two_screens_and_links_to_every_document_of_docs() {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    assert!(
        readme.lines().count() < 250,
        "README.md has {} lines",
        readme.lines().count()
    );
    for doc in documents().iter().skip(3) {
        let name = doc.file_name().and_then(|n| n.to_str()).expect("a name");
        assert!(
            readme.contains(&format!("](docs/{name})")),
            "README.md does not link to docs/{name}"
        );
    }
}

#[test]
fn anchors_follow_githubs_rules() {
    let text = "# A\n## On the vehicle: `launch`, or systemd\n## MAVLink stamps (`cargo test --test x -- --nocapture`)\n## Speed ÷ VQF's 1.14×\n## A\n```\n# not a heading\n```\n";
    let a = anchors(text);
    assert!(a.contains("a"));
    assert!(a.contains("a-1"));
    assert!(a.contains("on-the-vehicle-launch-or-systemd"));
    assert!(a.contains("mavlink-stamps-cargo-test---test-x------nocapture"));
    assert!(a.contains("speed--vqfs-114"));
    assert!(!a.contains("not-a-heading"));
}

#[test]
fn links_in_code_are_not_links() {
    assert_eq!(
        link_targets("see [a](b.md#c) and `[x](y)`, [d](https://e)"),
        vec!["b.md#c".to_owned(), "https://e".to_owned()]
    );
}
