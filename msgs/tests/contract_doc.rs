//! docs/plant-contract.md is enough on its own: every message type of msgs has a field table
//! there naming each of its fields, and every variant of its enums is spelt.

use std::collections::BTreeMap;

/// (type name, its fields) of every `pub struct` and (enum name, its variants) of every
/// `pub enum` in msgs/src/types/, read from the source.
fn wire_types() -> (BTreeMap<String, Vec<String>>, BTreeMap<String, Vec<String>>) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/src/types");
    let (mut structs, mut enums) = (BTreeMap::new(), BTreeMap::new());
    for entry in std::fs::read_dir(dir).unwrap() {
        let text = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        let mut current: Option<(bool, String)> = None;
        for line in text.lines() {
            if let Some(rest) = line.strip_prefix("pub struct ").or_else(|| line.strip_prefix("pub enum ")) {
                let name = rest.split([' ', '{', '<']).next().unwrap().to_string();
                current = Some((line.starts_with("pub struct"), name));
                continue;
            }
            if line.starts_with('}') {
                current = None;
                continue;
            }
            let Some((is_struct, name)) = &current else { continue };
            if *is_struct {
                if let Some(field) = line.trim().strip_prefix("pub ").and_then(|f| f.split_once(':')) {
                    structs.entry(name.clone()).or_insert_with(Vec::new).push(field.0.to_string());
                }
            } else if line.starts_with("    ") && !line.starts_with("     ") && !line.trim_start().starts_with("//") {
                let variant = line.trim().split([' ', '{', ',', '(']).next().unwrap();
                if variant.chars().next().is_some_and(char::is_uppercase) {
                    enums.entry(name.clone()).or_insert_with(Vec::new).push(variant.to_string());
                }
            }
        }
    }
    (structs, enums)
}

#[test]
fn every_message_and_field_of_msgs_is_in_the_contracts_tables() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/plant-contract.md")).unwrap();
    let (structs, enums) = wire_types();
    assert!(structs.len() >= 15 && structs.contains_key("PlantSpec"), "read too few types: {structs:?}");
    assert_eq!(structs["Heartbeat"].len(), 10, "{structs:?}");
    assert_eq!(enums["EpisodeKind"], ["Start", "End", "Shutdown"]);
    assert_eq!(enums["PolicyKind"], ["Linear", "Mlp", "TimeVaryingLinear"]);
    let mut missing = Vec::new();
    for (name, fields) in &structs {
        if !doc.contains(&format!("`{name}`"))
            && !doc.contains(&format!("#### {name}"))
            && !doc.contains(&format!("| {name} field"))
        {
            missing.push(format!("message {name}"));
        }
        for field in fields {
            if !doc.contains(&format!("`{field}`")) {
                missing.push(format!("{name}.{field}"));
            }
        }
    }
    for (name, variants) in &enums {
        if !doc.contains(name) {
            missing.push(format!("enum {name}"));
        }
        for variant in variants {
            if !doc.contains(&format!("\"{variant}\"")) {
                missing.push(format!("{name}::{variant}"));
            }
        }
    }
    assert!(missing.is_empty(), "docs/plant-contract.md does not document: {missing:?}");
}
