//! Moving the nodes: a cloud that moves between evaluations, its neighbour lists reused
//! ([`moving`]), the capped, wall-respecting displacement of one step ([`adapt`]), the
//! walls and the distance to them ([`walls`]), and the velocity fields of the advection
//! studies ([`fields`]).

pub mod adapt;
pub mod fields;
pub mod moving;
pub mod walls;
