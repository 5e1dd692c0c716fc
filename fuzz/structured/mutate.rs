//! The mutations: byte-level (flips, random bytes, inserts, deletes, duplicated ranges, truncation), splices of
//! two corpus entries, line-level (drop, duplicate, swap), and token-level (a number replaced by an extreme value,
//! NaN or Inf, a token swapped for a dictionary word, a token deleted or doubled). Each input gets a short stack.

use rand::Rng;
use rand::rngs::StdRng;

/// Numbers that break naive parsers: extremes, signs, NaN/Inf spellings, overflowing integers, denormals.
pub const EXTREME_NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "NaN",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    "-Infinity",
    "1e308",
    "-1e308",
    "1e309",
    "1e-320",
    "4.9e-324",
    "2147483647",
    "2147483648",
    "-2147483649",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "18446744073709551616",
    "99999999999999999999999",
    "0.000000000000000000001",
    "1.7976931348623157e308",
    "65535",
    "65536",
    "9999",
    "10000",
    "-9999",
    "1e9",
    "1e-9",
    "0x10",
    "1_000",
    "+5",
    ".5",
    "5.",
    "-.",
    "--1",
    "1e",
    "e5",
];

/// Byte-level and dictionary mutations of corpus inputs (flips, inserts, splices, number rewrites).
pub struct Mutator {
    dictionary: &'static [&'static str],
    max_len: usize,
}

impl Mutator {
    /// A mutator that inserts words of `dictionary` and never grows an input beyond `max_len` bytes.
    pub fn new(dictionary: &'static [&'static str], max_len: usize) -> Self {
        Mutator {
            dictionary,
            max_len: max_len.max(1),
        }
    }

    /// A mutant of `base`; `other` is a second corpus entry for splices.
    pub fn mutate(&self, rng: &mut StdRng, base: &[u8], other: &[u8]) -> Vec<u8> {
        let mut data = base.to_vec();
        let rounds = 1 + rng.random_range(0..4u32) * rng.random_range(0..3u32);
        for _ in 0..rounds {
            self.mutate_once(rng, &mut data, other);
            if data.len() > self.max_len {
                data.truncate(self.max_len);
            }
        }
        data
    }

    fn mutate_once(&self, rng: &mut StdRng, data: &mut Vec<u8>, other: &[u8]) {
        match rng.random_range(0..16u32) {
            0 => flip_bit(rng, data),
            1 => set_random_byte(rng, data),
            2 => set_interesting_byte(rng, data),
            3 => insert_random_bytes(rng, data),
            4 => delete_range(rng, data),
            5 => duplicate_range(rng, data),
            6 => truncate(rng, data),
            7 => splice(rng, data, other),
            8 => delete_line(rng, data),
            9 => duplicate_line(rng, data),
            10 => swap_lines(rng, data),
            11 | 12 => replace_number(rng, data),
            13 => self.insert_word(rng, data),
            14 => self.replace_token(rng, data),
            _ => double_or_drop_token(rng, data),
        }
    }

    fn insert_word(&self, rng: &mut StdRng, data: &mut Vec<u8>) {
        let word = pick_word(rng, self.dictionary);
        let at = rng.random_range(0..=data.len());
        data.splice(at..at, word.bytes());
    }

    fn replace_token(&self, rng: &mut StdRng, data: &mut Vec<u8>) {
        let Some((start, end)) = random_token(rng, data) else {
            self.insert_word(rng, data);
            return;
        };
        let word = pick_word(rng, self.dictionary);
        data.splice(start..end, word.bytes());
    }
}

fn pick_word(rng: &mut StdRng, dictionary: &[&'static str]) -> &'static str {
    if !dictionary.is_empty() && rng.random_bool(0.7) {
        dictionary[rng.random_range(0..dictionary.len())]
    } else {
        EXTREME_NUMBERS[rng.random_range(0..EXTREME_NUMBERS.len())]
    }
}

fn flip_bit(rng: &mut StdRng, data: &mut [u8]) {
    if data.is_empty() {
        return;
    }
    let at = rng.random_range(0..data.len());
    data[at] ^= 1 << rng.random_range(0..8u32);
}

fn set_random_byte(rng: &mut StdRng, data: &mut Vec<u8>) {
    if data.is_empty() {
        data.push(rng.random());
        return;
    }
    let at = rng.random_range(0..data.len());
    data[at] = rng.random();
}

/// Bytes that mean something to text formats: separators, quotes, brackets, NUL, a UTF-8 lead byte, DEL.
const INTERESTING_BYTES: &[u8] = b"\0\n\r\t ,;:.-+eE\"'{}[]<>/\\#$@%&=\x7f\xc3\xff";

fn set_interesting_byte(rng: &mut StdRng, data: &mut Vec<u8>) {
    let byte = INTERESTING_BYTES[rng.random_range(0..INTERESTING_BYTES.len())];
    if data.is_empty() || rng.random_bool(0.3) {
        let at = rng.random_range(0..=data.len());
        data.insert(at, byte);
    } else {
        let at = rng.random_range(0..data.len());
        data[at] = byte;
    }
}

fn insert_random_bytes(rng: &mut StdRng, data: &mut Vec<u8>) {
    let count = rng.random_range(1..=16usize);
    let at = rng.random_range(0..=data.len());
    let bytes: Vec<u8> = (0..count).map(|_| rng.random()).collect();
    data.splice(at..at, bytes);
}

fn random_range_of(rng: &mut StdRng, len: usize) -> Option<(usize, usize)> {
    if len == 0 {
        return None;
    }
    let start = rng.random_range(0..len);
    let longest = (len - start).min(if rng.random_bool(0.8) { 16 } else { len });
    let end = start + rng.random_range(1..=longest.max(1));
    Some((start, end.min(len)))
}

fn delete_range(rng: &mut StdRng, data: &mut Vec<u8>) {
    if let Some((start, end)) = random_range_of(rng, data.len()) {
        data.drain(start..end);
    }
}

fn duplicate_range(rng: &mut StdRng, data: &mut Vec<u8>) {
    if let Some((start, end)) = random_range_of(rng, data.len()) {
        let copy = data[start..end].to_vec();
        let at = rng.random_range(0..=data.len());
        data.splice(at..at, copy);
    }
}

fn truncate(rng: &mut StdRng, data: &mut Vec<u8>) {
    if !data.is_empty() {
        let keep = rng.random_range(0..data.len());
        data.truncate(keep);
    }
}

fn splice(rng: &mut StdRng, data: &mut Vec<u8>, other: &[u8]) {
    let cut = rng.random_range(0..=data.len());
    let from = rng.random_range(0..=other.len());
    data.truncate(cut);
    data.extend_from_slice(&other[from..]);
}

fn line_ranges(data: &[u8]) -> Vec<(usize, usize)> {
    let mut ranges = Vec::new();
    let mut start = 0;
    for (i, byte) in data.iter().enumerate() {
        if *byte == b'\n' {
            ranges.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < data.len() {
        ranges.push((start, data.len()));
    }
    ranges
}

fn random_line(rng: &mut StdRng, data: &[u8]) -> Option<(usize, usize)> {
    let lines = line_ranges(data);
    if lines.is_empty() {
        return None;
    }
    Some(lines[rng.random_range(0..lines.len())])
}

fn delete_line(rng: &mut StdRng, data: &mut Vec<u8>) {
    if let Some((start, end)) = random_line(rng, data) {
        data.drain(start..end);
    }
}

fn duplicate_line(rng: &mut StdRng, data: &mut Vec<u8>) {
    if let Some((start, end)) = random_line(rng, data) {
        let copy = data[start..end].to_vec();
        let times = if rng.random_bool(0.9) {
            1
        } else {
            rng.random_range(2..20)
        };
        for _ in 0..times {
            data.splice(end..end, copy.iter().copied());
        }
    }
}

fn swap_lines(rng: &mut StdRng, data: &mut Vec<u8>) {
    let lines = line_ranges(data);
    if lines.len() < 2 {
        return;
    }
    let a = rng.random_range(0..lines.len());
    let b = rng.random_range(0..lines.len());
    let (first, second) = (lines[a.min(b)], lines[a.max(b)]);
    if first == second {
        return;
    }
    let mut out = Vec::with_capacity(data.len());
    out.extend_from_slice(&data[..first.0]);
    out.extend_from_slice(&data[second.0..second.1]);
    out.extend_from_slice(&data[first.1..second.0]);
    out.extend_from_slice(&data[first.0..first.1]);
    out.extend_from_slice(&data[second.1..]);
    *data = out;
}

fn is_token_byte(byte: u8) -> bool {
    byte.is_ascii_alphanumeric() || matches!(byte, b'.' | b'-' | b'+' | b'_')
}

/// A random maximal run of token bytes (a word or a number).
fn random_token(rng: &mut StdRng, data: &[u8]) -> Option<(usize, usize)> {
    if data.is_empty() {
        return None;
    }
    for _ in 0..8 {
        let probe = rng.random_range(0..data.len());
        if !is_token_byte(data[probe]) {
            continue;
        }
        let mut start = probe;
        while start > 0 && is_token_byte(data[start - 1]) {
            start -= 1;
        }
        let mut end = probe;
        while end < data.len() && is_token_byte(data[end]) {
            end += 1;
        }
        return Some((start, end));
    }
    None
}

/// A random number in the text (digits with sign, point, exponent).
fn random_number(rng: &mut StdRng, data: &[u8]) -> Option<(usize, usize)> {
    let digits: Vec<usize> = data
        .iter()
        .enumerate()
        .filter(|(_, b)| b.is_ascii_digit())
        .map(|(i, _)| i)
        .collect();
    if digits.is_empty() {
        return None;
    }
    let probe = digits[rng.random_range(0..digits.len())];
    let number_byte = |b: u8| b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E');
    let mut start = probe;
    while start > 0 && number_byte(data[start - 1]) {
        start -= 1;
    }
    if start > 0 && matches!(data[start - 1], b'-' | b'+') {
        start -= 1;
    }
    let mut end = probe;
    while end < data.len()
        && (number_byte(data[end])
            || matches!(data[end], b'-' | b'+') && end > 0 && matches!(data[end - 1], b'e' | b'E'))
    {
        end += 1;
    }
    Some((start, end))
}

fn replace_number(rng: &mut StdRng, data: &mut Vec<u8>) {
    let Some((start, end)) = random_number(rng, data) else {
        return;
    };
    let replacement: String = match rng.random_range(0..4u32) {
        0 | 1 => EXTREME_NUMBERS[rng.random_range(0..EXTREME_NUMBERS.len())].to_string(),
        2 => {
            // A nearby value: off-by-one bugs live at the edges of ranges.
            let text = String::from_utf8_lossy(&data[start..end]);
            match text.parse::<f64>() {
                Ok(value) => format!("{}", value + f64::from(rng.random_range(-2..=2i32))),
                Err(_) => "0".to_string(),
            }
        }
        _ => format!("{}", rng.random::<i64>() >> rng.random_range(0..63u32)),
    };
    data.splice(start..end, replacement.bytes());
}

fn double_or_drop_token(rng: &mut StdRng, data: &mut Vec<u8>) {
    let Some((start, end)) = random_token(rng, data) else {
        return;
    };
    if rng.random_bool(0.5) {
        data.drain(start..end);
    } else {
        let copy = data[start..end].to_vec();
        data.splice(end..end, copy);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn mutants_stay_within_the_length_limit_and_differ() {
        let mut rng = StdRng::seed_from_u64(1);
        let mutator = Mutator::new(&["G0", "X"], 64);
        let base = b"#1 G0 X200 Y0 Z150 F3000\n#2 P2220\n".to_vec();
        let mut changed = 0;
        for _ in 0..2000 {
            let mutant = mutator.mutate(&mut rng, &base, b"$1 ok\n");
            assert!(mutant.len() <= 64);
            changed += usize::from(mutant != base);
        }
        assert!(changed > 1800, "only {changed} of 2000 mutants differ");
    }

    #[test]
    fn numbers_are_found_with_sign_and_exponent() {
        let mut rng = StdRng::seed_from_u64(2);
        let data = b"X-1.5e+3".to_vec();
        let (start, end) = random_number(&mut rng, &data).unwrap();
        assert_eq!(&data[start..end], b"-1.5e+3");
    }
}
