//! Helpers shared by the fuzz targets: cutting the fuzzer's bytes into the chunks a socket or a
//! serial port would deliver, so every parser is exercised at arbitrary read boundaries too.

/// Splits `data` into a chunk-size prefix and the stream: the first byte (if any) chooses the
/// chunk length 1..=256, the rest is the stream.
pub fn chunked(data: &[u8]) -> (usize, &[u8]) {
    match data.split_first() {
        Some((&n, rest)) => (usize::from(n) + 1, rest),
        None => (1, data),
    }
}
