//! `parcelgcs`: the ground-control daemon's command line. Thin: parses arguments, sets up tracing,
//! loads the config and hands over to the library crates.
fn main() {}
