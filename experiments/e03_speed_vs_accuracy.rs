//! e03_speed_vs_accuracy: placeholder until the experiment lands.
fn main() {}
