//! Writes the key table the Python plant reads (`nodes/plant-sdk/…/keys.json`):
//! `cargo run --release -p timeless-msgs --example key_table`.

fn main() -> std::io::Result<()> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../nodes/plant-sdk/src/timeless_plant/keys.json");
    std::fs::write(path, timeless_msgs::key_table_json())?;
    println!("wrote {path}");
    Ok(())
}
