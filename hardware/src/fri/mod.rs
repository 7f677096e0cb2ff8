//! KUKA Fast Robot Interface 1.15: our protobuf codec ([`codec`]) and the
//! client session logic ([`client`]).

pub mod client;
pub mod codec;
