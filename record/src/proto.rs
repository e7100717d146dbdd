//! Protobuf on the columba channels. The schemas are derived from the record types
//! (`#[derive(foxglove::Encode)]`: every field typed, enums with their names) and put in the
//! package `columba`; a reader decodes a message by the schema its recording carries
//! ([`Decoder`]), so a recording reads back whatever version of these types wrote it.
use foxglove::Encode;
use prost_reflect::prost::Message;
use prost_reflect::{DescriptorPool, DynamicMessage, MessageDescriptor, SerializeOptions};
use std::collections::HashMap;

/// The protobuf package of the columba messages.
pub const PACKAGE: &str = "columba";

/// The schema of `T`, named `columba.<T>`.
pub fn schema<T: Encode>() -> foxglove::Schema {
    let s = T::get_schema().expect("a derived type has a schema");
    let mut set = prost_reflect::prost_types::FileDescriptorSet::decode(&s.data[..])
        .expect("the SDK writes a valid FileDescriptorSet");
    let short = s.name.rsplit('.').next().unwrap_or(&s.name).to_string();
    // The message's own file is the last; the ones before are what it imports.
    let file = set.file.last_mut().expect("a file");
    file.package = Some(PACKAGE.into());
    file.name = Some(format!("{PACKAGE}/{short}.proto"));
    foxglove::Schema::new(format!("{PACKAGE}.{short}"), "protobuf", set.encode_to_vec())
}

/// `msg` encoded into `buf` (cleared first).
pub fn encode<T: Encode>(msg: &T, buf: &mut Vec<u8>) {
    buf.clear();
    if let Some(n) = msg.encoded_len() {
        buf.reserve(n);
    }
    // Only a buffer too short fails, and a Vec grows.
    msg.encode(buf).unwrap_or_else(|e| panic!("encoding into a Vec: {e}"));
}

/// Decodes protobuf messages by their recorded schemas into serde values (field names as in the
/// schema, enums as numbers, every field present, 64-bit integers as numbers).
#[derive(Default)]
pub struct Decoder {
    /// By schema id (of one file).
    messages: HashMap<u16, MessageDescriptor>,
}

impl Decoder {
    /// The message `data` of the schema `id`, named `name` (a FileDescriptorSet `schema`).
    pub fn value(&mut self, id: u16, name: &str, schema: &[u8], data: &[u8]) -> Result<serde_json::Value, String> {
        let desc = match self.messages.get(&id) {
            Some(d) => d.clone(),
            None => {
                let pool = DescriptorPool::decode(schema).map_err(|e| format!("schema {name}: {e}"))?;
                let d = pool.get_message_by_name(name).ok_or_else(|| format!("schema {name}: no such message"))?;
                self.messages.insert(id, d.clone());
                d
            }
        };
        let msg = DynamicMessage::decode(desc, data).map_err(|e| format!("{name}: {e}"))?;
        let opts = SerializeOptions::new()
            .stringify_64_bit_integers(false)
            .use_enum_numbers(true)
            .skip_default_fields(false)
            .use_proto_field_name(true);
        msg.serialize_with_options(serde_json::value::Serializer, &opts).map_err(|e| format!("{name}: {e}"))
    }

    /// The message `data` of the schema `id` as a `T`.
    pub fn decode<T: serde::de::DeserializeOwned>(
        &mut self,
        id: u16,
        name: &str,
        schema: &[u8],
        data: &[u8],
    ) -> Result<T, String> {
        serde_json::from_value(self.value(id, name, schema, data)?).map_err(|e| format!("{name}: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FaultDetail, FaultEvent, Mode, ScenarioRecord, TempTarget, UavRecord, UavStates, Xyz};

    fn round_trip<T: Encode + serde::de::DeserializeOwned>(v: &T) -> T {
        let s = schema::<T>();
        let mut buf = Vec::new();
        encode(v, &mut buf);
        Decoder::default().decode(1, &s.name, &s.data, &buf).unwrap()
    }

    #[test]
    fn a_uav_record_round_trips_bit_for_bit_with_negative_zero_and_defaults() {
        let u = UavRecord {
            id: 7,
            position: Xyz { x: -0.0, y: 1e-300, z: f64::MAX },
            velocity: Xyz { x: 0.0, y: -1.5, z: 0.1 + 0.2 },
            speed: 12.345678901234567,
            heading: -std::f64::consts::PI,
            climb_rate: 0.0,
            mode: Mode::Hierarchical,
            temp_target: TempTarget { active: false, x: 0.0, y: 0.0 },
            rank: 0,
            informed: false,
            lost: true,
        };
        let mut e = u;
        (e.id, e.mode, e.informed) = (8, Mode::Egalitarian, true);
        let mut s = UavStates::default();
        s.fill(12, 1.2, &[u, e]);
        let back = round_trip(&s);
        assert_eq!(back, s);
        assert_eq!((back.checked_len(), back.get(0), back.get(1)), (Some(2), Some(u), Some(e)));
        assert_eq!(back.x[0].to_bits(), (-0.0f64).to_bits());
    }

    #[test]
    fn schemas_are_in_the_columba_package_and_name_the_enum() {
        let s = schema::<UavStates>();
        assert_eq!((s.name.as_str(), s.encoding.as_str()), ("columba.UavStates", "protobuf"));
        let pool = DescriptorPool::decode(&s.data[..]).unwrap();
        let m = pool.get_message_by_name("columba.UavStates").unwrap();
        let mode = m.get_field_by_name("mode").unwrap();
        let prost_reflect::Kind::Enum(e) = mode.kind() else { panic!("mode is an enum") };
        let names: Vec<(String, i32)> = e.values().map(|v| (v.name().to_string(), v.number())).collect();
        assert_eq!(names, [("Egalitarian".to_string(), 0), ("Hierarchical".to_string(), 1)]);
        assert!(m.get_field_by_name("x").unwrap().is_list());
    }

    #[test]
    fn optional_fields_stay_absent_and_lists_empty() {
        let e = FaultEvent { t: 1.5, kind: "uav-lost".into(), uav: Some(3), detail: FaultDetail::default() };
        assert_eq!(round_trip(&e), e);
        let e = FaultEvent {
            t: 2.0,
            kind: "restart".into(),
            uav: None,
            detail: FaultDetail { agent: Some(0), uavs: vec![0, 1], path: Some("exit".into()), ..Default::default() },
        };
        assert_eq!(round_trip(&e), e);
        let s = columba_world::scenario::load("paper").unwrap();
        let mut r = ScenarioRecord::new(&s, 9, columba_world::Variant::NoTempTargets, "scale", "sim");
        r.losses = vec![crate::LossRecord { uav: 2, t: 3.5 }];
        let back = round_trip(&r);
        assert_eq!(back, r);
        assert_eq!(back.variant().unwrap(), columba_world::Variant::NoTempTargets);
    }
}
