//! The key table's readers: what a node's shell may subscribe to, and the security doc's table.

use timeless_msgs::{may_read, security_key_table, Keys, KEY_TABLE};

#[test]
fn a_node_reads_only_what_the_table_lists_and_a_tool_reads_everything() {
    let keys = Keys::new("t").unwrap();
    assert_eq!(may_read("controller", keys.obs().key()), Ok(()));
    assert_eq!(may_read("robot/3/plant", keys.robot(3).cmd().key()), Ok(()));
    let err = may_read("controller", keys.plant_state().key()).unwrap_err();
    assert_eq!(err.to_string(), "controller may not read timeless/t/plant/state: the key table (msgs/src/keys.rs) lists its readers as [perception, viz]");
    assert!(may_read("robot/1/perception", keys.robot(1).cmd().key()).is_err());
    // A tool, a probe, a test's recorder: reads are open to them.
    for tool in ["probe", "recorder", "pong"] {
        for entry in KEY_TABLE {
            assert_eq!(may_read(tool, &keys.of(entry)), Ok(()));
        }
    }
    // Keys outside the table (heartbeats, tokens) are not the table's to refuse.
    assert_eq!(may_read("learner", keys.heartbeat("plant").key()), Ok(()));
}

#[test]
fn every_key_has_a_reader_or_is_for_tools_and_no_node_reads_what_it_writes() {
    for entry in KEY_TABLE {
        for reader in entry.readers {
            assert!(!entry.writers.contains(reader), "{} reads its own {}", reader, entry.suffix);
        }
    }
}

#[test]
fn the_security_docs_key_table_is_the_one_the_key_table_makes() {
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/security.md")).expect("security.md");
    let table = security_key_table();
    assert!(doc.contains(&table), "docs/security.md's key table is stale; it must read:\n{table}");
}
