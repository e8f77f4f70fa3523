//! e06_direct_lighting_strategies: placeholder until the experiment lands.
fn main() {}
