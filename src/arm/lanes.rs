//! Numbers that are one simulation (`f64`) or several advanced in lockstep ([`F64x4`], four
//! grid points of one structure). The compiled chain and the batched right-hand side are
//! written once over [`Lane`]; at `f64` they are the scalar path.
//!
//! Every operation is the IEEE operation of each lane (add, subtract, multiply, divide,
//! square root: correctly rounded, no fused multiply-add), and `sin`/`cos` call `f64::sin` and
//! `f64::cos` lane by lane, so each lane of a batch computes bit for bit what the scalar path
//! computes for its point (tests/batched.rs).
//!
//! [`F64x4`] is a plain `[f64; 4]` whose operations are element loops, which the compiler
//! turns into SSE2 pairs on the x86-64 baseline (no `target-cpu` flag, so the binary runs on
//! any x86-64). A SIMD crate would add nothing the lanes use: they need the five IEEE
//! operations and per-lane scalar `sin`/`cos`, and the portable crates on stable Rust (`wide`,
//! `pulp`) pick their width from compile-time target features too, or need run-time dispatch
//! into code compiled for AVX2; docs/performance.md ("Batched lanes") says why that is not
//! done yet.

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// One simulation's number, or a fixed number of them in lockstep.
pub trait Lane:
    Copy
    + std::fmt::Debug
    + Send
    + Sync
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + 'static
{
    /// simulations per number
    const N: usize;
    fn splat(v: f64) -> Self;
    /// lane `i` (`i < N`)
    fn lane(self, i: usize) -> f64;
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    fn sqrt(self) -> Self;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    #[inline(always)]
    fn zero() -> Self {
        Self::splat(0.0)
    }
}

impl Lane for f64 {
    const N: usize = 1;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn lane(self, _i: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        f64::cos(self)
    }
}

/// Four simulations in lockstep.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C, align(32))]
pub struct F64x4(pub [f64; 4]);

macro_rules! binop {
    ($tr:ident, $f:ident, $op:tt, $tra:ident, $fa:ident) => {
        impl $tr for F64x4 {
            type Output = F64x4;
            #[inline(always)]
            fn $f(self, o: F64x4) -> F64x4 {
                let (a, b) = (self.0, o.0);
                F64x4([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
        impl $tra for F64x4 {
            #[inline(always)]
            fn $fa(&mut self, o: F64x4) {
                *self = *self $op o;
            }
        }
    };
}
binop!(Add, add, +, AddAssign, add_assign);
binop!(Sub, sub, -, SubAssign, sub_assign);
binop!(Mul, mul, *, MulAssign, mul_assign);

impl Div for F64x4 {
    type Output = F64x4;
    #[inline(always)]
    fn div(self, o: F64x4) -> F64x4 {
        let (a, b) = (self.0, o.0);
        F64x4([a[0] / b[0], a[1] / b[1], a[2] / b[2], a[3] / b[3]])
    }
}

impl Neg for F64x4 {
    type Output = F64x4;
    #[inline(always)]
    fn neg(self) -> F64x4 {
        let a = self.0;
        F64x4([-a[0], -a[1], -a[2], -a[3]])
    }
}

impl Lane for F64x4 {
    const N: usize = 4;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        F64x4([v; 4])
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.0[i]
    }
    #[inline(always)]
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        F64x4(std::array::from_fn(f))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let a = self.0;
        F64x4([a[0].sqrt(), a[1].sqrt(), a[2].sqrt(), a[3].sqrt()])
    }
    #[inline(always)]
    fn sin(self) -> Self {
        let a = self.0;
        F64x4([a[0].sin(), a[1].sin(), a[2].sin(), a[3].sin()])
    }
    #[inline(always)]
    fn cos(self) -> Self {
        let a = self.0;
        F64x4([a[0].cos(), a[1].cos(), a[2].cos(), a[3].cos()])
    }
}
