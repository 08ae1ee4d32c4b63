//! Neighbours within a radius: the kd-tree ([`tree`]) and the cell grid of quasi-uniform
//! clouds ([`grid`]), the search that makes the CSR neighbour lists with either
//! ([`search`]), and the permutations of per-node arrays between the input order and
//! their spatial orders ([`permutation`]).

pub mod grid;
pub mod permutation;
pub mod search;
pub mod tree;
