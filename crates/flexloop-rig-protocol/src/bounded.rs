//! Fixed-capacity lists and joint names, stored inline: what a message holds without a heap.

use crate::MAX_JOINT_NAME;
use core::borrow::Borrow;
use core::fmt;
use core::hash::{Hash, Hasher};
use core::ops::{Deref, DerefMut};

/// More elements (or name bytes) than a capacity holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CapacityError {
    /// The capacity.
    pub capacity: usize,
}

impl fmt::Display for CapacityError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "more than the capacity of {}", self.capacity)
    }
}

impl core::error::Error for CapacityError {}

/// A list of at most `N` values, stored inline; it reads as a slice.
#[derive(Clone, Copy)]
pub struct List<T, const N: usize> {
    items: [T; N],
    len: usize,
}

impl<T: Copy + Default, const N: usize> List<T, N> {
    /// The most values the list holds.
    pub const CAPACITY: usize = N;

    /// An empty list.
    pub fn new() -> Self {
        List {
            items: [T::default(); N],
            len: 0,
        }
    }

    /// The list of `items`, or an error if they are more than `N`.
    pub fn from_slice(items: &[T]) -> Result<Self, CapacityError> {
        let mut list = Self::new();
        list.extend_from_slice(items)?;
        Ok(list)
    }

    /// The list of what `items` yields, or an error as soon as it yields more than `N`.
    pub fn try_from_iter(items: impl IntoIterator<Item = T>) -> Result<Self, CapacityError> {
        let mut list = Self::new();
        for item in items {
            list.push(item)?;
        }
        Ok(list)
    }

    /// Appends `item`, or leaves the list as it is if it is full.
    pub fn push(&mut self, item: T) -> Result<(), CapacityError> {
        let slot = self
            .items
            .get_mut(self.len)
            .ok_or(CapacityError { capacity: N })?;
        *slot = item;
        self.len += 1;
        Ok(())
    }

    /// Appends all of `items`, or none if they do not all fit.
    pub fn extend_from_slice(&mut self, items: &[T]) -> Result<(), CapacityError> {
        let end = self.len + items.len();
        let slots = self
            .items
            .get_mut(self.len..end)
            .ok_or(CapacityError { capacity: N })?;
        slots.copy_from_slice(items);
        self.len = end;
        Ok(())
    }

    /// Empties the list.
    pub fn clear(&mut self) {
        self.len = 0;
    }
}

impl<T, const N: usize> List<T, N> {
    /// The values, as a slice.
    pub fn as_slice(&self) -> &[T] {
        self.items.get(..self.len).unwrap_or_default()
    }

    /// The values, as a mutable slice (the length stays).
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        self.items.get_mut(..self.len).unwrap_or_default()
    }
}

impl<T: Copy + Default, const N: usize> Default for List<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T, const N: usize> Deref for List<T, N> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        self.as_slice()
    }
}

impl<T, const N: usize> DerefMut for List<T, N> {
    fn deref_mut(&mut self) -> &mut [T] {
        self.as_mut_slice()
    }
}

impl<T: PartialEq, const N: usize> PartialEq for List<T, N> {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl<T: Eq, const N: usize> Eq for List<T, N> {}

impl<T: fmt::Debug, const N: usize> fmt::Debug for List<T, N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.as_slice().fmt(f)
    }
}

impl<T: Copy + Default, const N: usize> TryFrom<&[T]> for List<T, N> {
    type Error = CapacityError;
    fn try_from(items: &[T]) -> Result<Self, CapacityError> {
        Self::from_slice(items)
    }
}

impl<'a, T, const N: usize> IntoIterator for &'a List<T, N> {
    type Item = &'a T;
    type IntoIter = core::slice::Iter<'a, T>;
    fn into_iter(self) -> Self::IntoIter {
        self.as_slice().iter()
    }
}

impl<T, const N: usize> IntoIterator for List<T, N> {
    type Item = T;
    type IntoIter = core::iter::Take<core::array::IntoIter<T, N>>;
    fn into_iter(self) -> Self::IntoIter {
        self.items.into_iter().take(self.len)
    }
}

/// A joint's name: UTF-8 of at most [`MAX_JOINT_NAME`] bytes, stored inline; it reads as a
/// `str`.
// The bytes past `len` are always zero, so the derived equality is the names' equality.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct JointName {
    bytes: [u8; MAX_JOINT_NAME],
    len: u8,
}

impl JointName {
    /// The name `name`, or an error if it is longer than [`MAX_JOINT_NAME`] bytes.
    pub fn new(name: &str) -> Result<Self, CapacityError> {
        let mut out = Self::default();
        out.bytes
            .get_mut(..name.len())
            .ok_or(CapacityError {
                capacity: MAX_JOINT_NAME,
            })?
            .copy_from_slice(name.as_bytes());
        // At most MAX_JOINT_NAME ≤ 255 bytes (checked at compile time in the crate root).
        out.len = name.len() as u8;
        Ok(out)
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Always whole UTF-8 of at most MAX_JOINT_NAME bytes: `new` copies a `str`.
        let bytes = self.bytes.get(..usize::from(self.len)).unwrap_or_default();
        core::str::from_utf8(bytes).unwrap_or_default()
    }
}

impl Default for JointName {
    /// The empty name.
    fn default() -> Self {
        JointName {
            bytes: [0; MAX_JOINT_NAME],
            len: 0,
        }
    }
}

impl Deref for JointName {
    type Target = str;
    fn deref(&self) -> &str {
        self.as_str()
    }
}

impl AsRef<str> for JointName {
    fn as_ref(&self) -> &str {
        self.as_str()
    }
}

/// So that a slice of names joins (`names.join(", ")`) and looks up as `str`s do.
impl Borrow<str> for JointName {
    fn borrow(&self) -> &str {
        self.as_str()
    }
}

impl Hash for JointName {
    fn hash<H: Hasher>(&self, state: &mut H) {
        self.as_str().hash(state);
    }
}

impl TryFrom<&str> for JointName {
    type Error = CapacityError;
    fn try_from(name: &str) -> Result<Self, CapacityError> {
        Self::new(name)
    }
}

impl PartialEq<str> for JointName {
    fn eq(&self, other: &str) -> bool {
        self.as_str() == other
    }
}

impl PartialEq<&str> for JointName {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

impl fmt::Debug for JointName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.as_str().fmt(f)
    }
}

impl fmt::Display for JointName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}
