//! Operator overloading, so model code reads like the paper: `(x.conv2d(&w, &opts)? + &b).relu()`.
//!
//! Operators panic with the op and both shapes when the operands do not broadcast; the named
//! methods (`add`, `mul`, …) return a `Result` instead.

use std::ops::{Add, Div, Mul, Neg, Sub};

use fathom_tensor::Float;

use crate::Var;

macro_rules! overload {
    ($tr:ident, $m:ident) => {
        impl<T: Float> $tr<&Var<T>> for &Var<T> {
            type Output = Var<T>;
            fn $m(self, rhs: &Var<T>) -> Var<T> {
                Var::$m(self, rhs).unwrap_or_else(|e| panic!("{e}"))
            }
        }
        impl<T: Float> $tr<Var<T>> for Var<T> {
            type Output = Var<T>;
            fn $m(self, rhs: Var<T>) -> Var<T> {
                Var::$m(&self, &rhs).unwrap_or_else(|e| panic!("{e}"))
            }
        }
        impl<T: Float> $tr<&Var<T>> for Var<T> {
            type Output = Var<T>;
            fn $m(self, rhs: &Var<T>) -> Var<T> {
                Var::$m(&self, rhs).unwrap_or_else(|e| panic!("{e}"))
            }
        }
        impl<T: Float> $tr<Var<T>> for &Var<T> {
            type Output = Var<T>;
            fn $m(self, rhs: Var<T>) -> Var<T> {
                Var::$m(self, &rhs).unwrap_or_else(|e| panic!("{e}"))
            }
        }
    };
}

overload!(Add, add);
overload!(Sub, sub);
overload!(Mul, mul);
overload!(Div, div);

impl<T: Float> Neg for &Var<T> {
    type Output = Var<T>;
    fn neg(self) -> Var<T> {
        Var::neg(self)
    }
}

impl<T: Float> Neg for Var<T> {
    type Output = Var<T>;
    fn neg(self) -> Var<T> {
        Var::neg(&self)
    }
}

impl<T: Float> Add<T> for &Var<T> {
    type Output = Var<T>;
    fn add(self, rhs: T) -> Var<T> {
        self.add_scalar(rhs)
    }
}

impl<T: Float> Mul<T> for &Var<T> {
    type Output = Var<T>;
    fn mul(self, rhs: T) -> Var<T> {
        self.mul_scalar(rhs)
    }
}
