//! Reading a request line the way the firmware's `process_next_command()` does (id prefix, command word,
//! letter parameters), and printing numbers and replies the way it does.

use nalgebra::Vector3;

use crate::arm::command::ErrorCode;
use crate::arm::kinematics::JointAngles;

/// A parsed request line: command word and its letter parameters.
#[derive(Debug, Clone)]
pub(super) struct Request {
    pub letter: char,
    pub code: u32,
    pub params: Vec<(char, Option<f64>)>,
    pub garbage: bool,
}

impl Request {
    /// `None`: absent; `Some(Err)`: present but not a number.
    pub fn get(&self, letter: char) -> Option<Result<f64, ()>> {
        self.params
            .iter()
            .find(|(l, _)| *l == letter)
            .map(|(_, v)| v.ok_or(()))
    }
}

/// Stretch, base rotation (firmware B) and height of a tool point.
pub(super) fn to_polar(point: &Vector3<f64>) -> (f64, f64, f64) {
    (
        point.x.hypot(point.y),
        (point.x + 0.0).atan2(-point.y).to_degrees(),
        point.z,
    )
}

pub(super) fn from_polar(stretch: f64, rotation_deg: f64, height: f64) -> Vector3<f64> {
    let rotation = rotation_deg.to_radians();
    Vector3::new(stretch * rotation.sin(), -stretch * rotation.cos(), height)
}

pub(super) fn xyz(request: &Request) -> Option<Vector3<f64>> {
    match (request.get('X'), request.get('Y'), request.get('Z')) {
        (Some(Ok(x)), Some(Ok(y)), Some(Ok(z))) if !request.garbage => Some(Vector3::new(x, y, z)),
        _ => None,
    }
}

pub(super) fn flag(request: &Request) -> Option<bool> {
    match request.get('V') {
        Some(Ok(0.0)) if !request.garbage => Some(false),
        Some(Ok(1.0)) if !request.garbage => Some(true),
        _ => None,
    }
}

/// Two decimals, as the firmware prints; never `-0.00`, which a host could read as a different number.
pub(super) fn fixed(value: f64) -> String {
    let text = format!("{value:.2}");
    if text == "-0.00" {
        "0.00".to_owned()
    } else {
        text
    }
}

pub(super) fn xyz_text(point: &Vector3<f64>) -> String {
    format!(
        "X{} Y{} Z{}",
        fixed(point.x),
        fixed(point.y),
        fixed(point.z)
    )
}

pub(super) fn blr(joints: &JointAngles) -> String {
    format!(
        "B{} L{} R{}",
        fixed(joints.base_deg),
        fixed(joints.lower_deg),
        fixed(joints.upper_deg)
    )
}

pub(super) fn ok_line(id: Option<u32>, payload: &str) -> String {
    let head = match id {
        Some(id) => format!("${id} ok"),
        None => "ok".to_owned(),
    };
    if payload.is_empty() {
        head
    } else {
        format!("{head} {payload}")
    }
}

pub(super) fn error_line(id: Option<u32>, code: ErrorCode) -> String {
    let code = code.number();
    match id {
        Some(id) => format!("${id} E{code}"),
        None => format!("E{code}"),
    }
}

/// Splits `#12 G0 X1` into the id and the command; a `#` not followed by a number stays part of the command
/// (and makes it unknown).
pub(super) fn split_id(text: &str) -> (Option<u32>, &str) {
    if let Some(rest) = text.strip_prefix('#') {
        let end = rest.find(char::is_whitespace).unwrap_or(rest.len());
        if let Ok(id) = rest[..end].parse::<u32>() {
            return (Some(id), &rest[end..]);
        }
    }
    (None, text)
}

/// The command word and parameters; `None` if the line does not start with a G, M or P code.
pub(super) fn parse_request(text: &str) -> Option<Request> {
    let mut chars = text.char_indices().peekable();
    let (_, letter) = chars.next()?;
    if !matches!(letter, 'G' | 'M' | 'P') {
        return None;
    }
    let mut code_end = 1;
    while let Some(&(i, c)) = chars.peek() {
        if c.is_ascii_digit() {
            code_end = i + 1;
            chars.next();
        } else {
            break;
        }
    }
    if code_end == 1 {
        return None;
    }
    let code: u32 = text[1..code_end].parse().ok()?;
    let rest = &text[code_end..];
    if rest.chars().next().is_some_and(|c| !c.is_whitespace()) {
        // "G0X1" is read by Marlin, but "G0.5" or "G0abc" is not a command word.
        if !rest.starts_with(|c: char| c.is_ascii_uppercase()) {
            return None;
        }
    }
    let mut params = Vec::new();
    let mut garbage = false;
    let bytes = rest.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        let c = bytes[i];
        if c.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        if c.is_ascii_uppercase() {
            let start = i + 1;
            let mut end = start;
            while end < bytes.len() && matches!(bytes[end], b'0'..=b'9' | b'.' | b'-' | b'+') {
                end += 1;
            }
            let value = rest
                .get(start..end)
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|v| v.is_finite());
            let followed_by_junk = end < bytes.len()
                && !bytes[end].is_ascii_whitespace()
                && !bytes[end].is_ascii_uppercase();
            let value = if followed_by_junk { None } else { value };
            params.push((char::from(c), value));
            i = end;
            if followed_by_junk {
                while i < bytes.len() && !bytes[i].is_ascii_whitespace() {
                    i += 1;
                }
            }
        } else {
            garbage = true;
            while i < bytes.len() && !bytes[i].is_ascii_whitespace() {
                i += 1;
            }
        }
    }
    Some(Request {
        letter,
        code,
        params,
        garbage,
    })
}
