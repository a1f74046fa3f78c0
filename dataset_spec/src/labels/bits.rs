//! Per-vertex flags of both hands as two strings of `0`/`1` characters: a JSON array of
//! 4023 booleans is five times larger.

use serde::{Deserialize, Deserializer, Serializer};

use crate::codec::HANDS;

pub fn serialize<S: Serializer>(flags: &[Vec<bool>; HANDS], s: S) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeTuple;
    let mut t = s.serialize_tuple(HANDS)?;
    for hand in flags {
        t.serialize_element(&hand.iter().map(|&b| if b { '1' } else { '0' }).collect::<String>())?;
    }
    t.end()
}

pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[Vec<bool>; HANDS], D::Error> {
    let [a, b] = <[String; HANDS]>::deserialize(d)?;
    let parse = |s: String| {
        s.chars()
            .map(|c| match c {
                '0' => Ok(false),
                '1' => Ok(true),
                other => Err(serde::de::Error::custom(format!("visibility flag {other:?}, expected '0' or '1'"))),
            })
            .collect::<Result<Vec<bool>, D::Error>>()
    };
    Ok([parse(a)?, parse(b)?])
}
