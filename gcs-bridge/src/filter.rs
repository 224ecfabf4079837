//! Per-endpoint filters: allow or block by message id, source system and source component, for
//! the frames coming in from the endpoint and those going out to it.

use serde::Deserialize;

use crate::framing::Header;

/// Which way a frame crosses an endpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Received from the endpoint.
    In,
    /// About to be sent to the endpoint.
    Out,
}

/// Allow and block lists for one field; an empty allow list allows everything. A config may
/// give one of the two per field, not both (which one would win is a guess the reader makes).
#[derive(Clone, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(try_from = "RawRule<T>")]
#[serde(bound(deserialize = "T: Deserialize<'de>"))]
pub struct Rule<T> {
    /// Only these pass (when not empty).
    pub allow: Vec<T>,
    /// These never pass.
    pub block: Vec<T>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRule<T> {
    #[serde(default = "Vec::new")]
    allow: Vec<T>,
    #[serde(default = "Vec::new")]
    block: Vec<T>,
}

impl<T> TryFrom<RawRule<T>> for Rule<T> {
    type Error = &'static str;

    fn try_from(r: RawRule<T>) -> Result<Self, Self::Error> {
        if !r.allow.is_empty() && !r.block.is_empty() {
            return Err("give allow or block for a field, not both");
        }
        Ok(Rule {
            allow: r.allow,
            block: r.block,
        })
    }
}

impl<T: PartialEq> Rule<T> {
    fn passes(&self, value: T) -> bool {
        (self.allow.is_empty() || self.allow.contains(&value)) && !self.block.contains(&value)
    }
}

/// The rules for one direction.
#[derive(Clone, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rules {
    /// By message id.
    #[serde(default)]
    pub msg_id: Rule<u32>,
    /// By source system id.
    #[serde(default)]
    pub src_sys: Rule<u8>,
    /// By source component id.
    #[serde(default)]
    pub src_comp: Rule<u8>,
}

impl Rules {
    fn is_open(&self) -> bool {
        *self == Rules::default()
    }

    fn passes(&self, h: &Header) -> bool {
        self.msg_id.passes(h.msgid)
            && self.src_sys.passes(h.sysid)
            && self.src_comp.passes(h.compid)
    }
}

/// An endpoint's filter: `[endpoint.filter.in]` and `[endpoint.filter.out]` in the config.
#[derive(Clone, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Filter {
    /// Rules for frames received from the endpoint.
    #[serde(default, rename = "in")]
    pub inbound: Rules,
    /// Rules for frames sent to the endpoint.
    #[serde(default, rename = "out")]
    pub outbound: Rules,
}

impl Filter {
    /// Whether it passes every frame (inbound, outbound): no rule in that direction.
    pub fn is_open(&self) -> (bool, bool) {
        (self.inbound.is_open(), self.outbound.is_open())
    }

    /// Whether a frame with this header may cross the endpoint in `dir`.
    pub fn passes(&self, dir: Direction, h: &Header) -> bool {
        match dir {
            Direction::In => self.inbound.passes(h),
            Direction::Out => self.outbound.passes(h),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::framing::Version;

    fn header(msgid: u32, sysid: u8, compid: u8) -> Header {
        Header {
            version: Version::V2,
            payload_len: 0,
            seq: 0,
            sysid,
            compid,
            msgid,
            signed: false,
            known: true,
        }
    }

    #[test]
    fn allow_and_block_lists_apply_per_direction() {
        let f: Filter = toml::from_str(
            "[in]\nsrc_sys = { allow = [1] }\n[out]\nmsg_id = { block = [30] }\nsrc_comp = { block = [5] }",
        )
        .unwrap();
        assert!(f.passes(Direction::In, &header(30, 1, 1)));
        assert!(!f.passes(Direction::In, &header(0, 2, 1)));
        assert!(!f.passes(Direction::Out, &header(30, 1, 1)));
        assert!(!f.passes(Direction::Out, &header(0, 1, 5)));
        assert!(f.passes(Direction::Out, &header(0, 2, 1)));
        assert!(Filter::default().passes(Direction::Out, &header(30, 9, 9)));
    }

    #[test]
    fn allow_and_block_on_one_field_is_refused() {
        let e =
            toml::from_str::<Filter>("[in]\nsrc_sys = { allow = [1], block = [2] }\n").unwrap_err();
        assert!(e.message().contains("not both"), "{e}");
    }
}
