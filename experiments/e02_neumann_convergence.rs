//! e02_neumann_convergence: placeholder until the experiment lands.
fn main() {}
