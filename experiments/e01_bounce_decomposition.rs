//! e01_bounce_decomposition: placeholder until the experiment lands.
fn main() {}
