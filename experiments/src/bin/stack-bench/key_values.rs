//! The `key=value` lines the bench's child processes print (the plant's `command delay`, the
//! floor's, the ping's).

/// The value of `key` in a `key=value` line (`?` where it is missing).
pub fn field(line: &str, key: &str) -> String {
    line.split(&format!("{key}=")).nth(1).and_then(|v| v.split_whitespace().next()).unwrap_or("?").to_string()
}
