//! sol-depth-service (stream C owns this file; `adapt` is stream E's adaptation half).

mod adapt;

fn main() {}
