//! e04_stability: placeholder until the experiment lands.
fn main() {}
