//! e07_spp_convergence: placeholder until the experiment lands.
fn main() {}
