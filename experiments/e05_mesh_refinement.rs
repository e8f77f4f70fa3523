//! e05_mesh_refinement: placeholder until the experiment lands.
fn main() {}
