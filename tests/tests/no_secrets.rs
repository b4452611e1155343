//! No run's secrets in git: no tracked file lives under a `secrets/` folder (where the launcher
//! writes a run's passwords, session configurations and TLS keys) or holds a private key.

use std::path::Path;

#[test]
fn no_tracked_file_is_a_secret() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out =
        std::process::Command::new("git").arg("-C").arg(&root).args(["ls-files", "-z"]).output().expect("git ls-files");
    assert!(out.status.success(), "git ls-files: {}", String::from_utf8_lossy(&out.stderr));
    let files: Vec<&str> =
        std::str::from_utf8(&out.stdout).expect("utf-8 paths").split('\0').filter(|f| !f.is_empty()).collect();
    assert!(files.len() > 50, "not the repository's file list: {files:?}");
    // Spelt in two halves so that this file does not match itself.
    let marker = format!("PRIVATE {}-----", "KEY");
    let mut found = Vec::new();
    for file in files {
        if file.split('/').any(|part| part == "secrets") {
            found.push(format!("{file}: under a secrets/ folder"));
            continue;
        }
        let Ok(text) = std::fs::read(root.join(file)) else { continue };
        if String::from_utf8_lossy(&text).contains(&marker) {
            found.push(format!("{file}: holds a private key"));
        }
    }
    assert!(found.is_empty(), "secrets are tracked:\n{}", found.join("\n"));
}
