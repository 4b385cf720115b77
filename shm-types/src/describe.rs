//! The contract described as data: every message's fields (offset, type, documentation) and
//! every constant (value, documentation), taken from the definitions themselves by the macros
//! below. `CONTRACT.md`, the C header and the Python module are generated from this one source
//! (see [`crate::generate`]), so they cannot drift from the code.

/// The element type of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// `u8`.
    U8,
    /// `u32`.
    U32,
    /// `u64`.
    U64,
    /// `f64`.
    F64,
    /// The common [`Header`](crate::Header).
    Header,
}

impl Scalar {
    /// Size in bytes.
    pub const fn size(self) -> usize {
        match self {
            Scalar::U8 => 1,
            Scalar::U32 => 4,
            Scalar::U64 | Scalar::F64 => 8,
            Scalar::Header => core::mem::size_of::<crate::Header>(),
        }
    }

    /// The Rust spelling.
    pub const fn rust(self) -> &'static str {
        match self {
            Scalar::U8 => "u8",
            Scalar::U32 => "u32",
            Scalar::U64 => "u64",
            Scalar::F64 => "f64",
            Scalar::Header => "Header",
        }
    }
}

/// A field's type: a scalar, or a fixed array of them (`len > 1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldType {
    /// Element type.
    pub scalar: Scalar,
    /// Number of elements (1 for a plain scalar).
    pub len: usize,
}

impl FieldType {
    /// Size in bytes.
    pub const fn size(self) -> usize {
        self.scalar.size() * self.len
    }

    /// `f64`, `u64[3]`, … as the contract tables write it.
    pub fn spelled(self) -> String {
        if self.len == 1 {
            self.scalar.rust().to_string()
        } else {
            format!("{}[{}]", self.scalar.rust(), self.len)
        }
    }
}

/// A type that may appear in a message field.
pub trait WireType {
    /// Its description.
    const TYPE: FieldType;
}

macro_rules! scalar {
    ($($t:ty => $s:ident),*) => {$(
        impl WireType for $t {
            const TYPE: FieldType = FieldType { scalar: Scalar::$s, len: 1 };
        }
    )*};
}
scalar!(u8 => U8, u32 => U32, u64 => U64, f64 => F64, crate::Header => Header);

impl WireType for crate::Name32 {
    const TYPE: FieldType = FieldType {
        scalar: Scalar::U8,
        len: 32,
    };
}

impl<T: WireType, const N: usize> WireType for [T; N] {
    const TYPE: FieldType = FieldType {
        scalar: T::TYPE.scalar,
        len: T::TYPE.len * N,
    };
}

/// One field of a message.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// Field name.
    pub name: &'static str,
    /// Byte offset in the message.
    pub offset: usize,
    /// Type.
    pub ty: FieldType,
    /// Its rustdoc, lines joined by `\n`.
    pub doc: &'static str,
}

/// One message (or the header): what a client in any language needs to lay it out.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    /// Rust type name.
    pub name: &'static str,
    /// Cross-language type name (`xcav.v<N>.<Name>`), `None` for the header.
    pub type_name: Option<&'static str>,
    /// Its rustdoc, lines joined by `\n`.
    pub doc: &'static str,
    /// Size in bytes.
    pub size: usize,
    /// Alignment in bytes.
    pub align: usize,
    /// Fields in wire order.
    pub fields: &'static [Field],
}

/// A type whose layout the contract describes.
pub trait Described {
    /// Its layout.
    const LAYOUT: Layout;
}

/// One constant of the contract.
#[derive(Debug, Clone, Copy)]
pub struct Constant {
    /// Name.
    pub name: &'static str,
    /// Type (`u32` or `u64`).
    pub ty: &'static str,
    /// Value.
    pub value: u64,
    /// Its rustdoc.
    pub doc: &'static str,
}

/// Defines a `#[repr(C)]` struct of the contract, its [`Described`] layout and its
/// `ZeroCopySend` impl; `message` structs also get their [`Message`](crate::Message) impl and the
/// type name `xcav.v<CONTRACT_VERSION>.<Name>`. Order: doc comments, `#[derive(...)]`, further
/// attributes; fields carry doc comments, then optional `serde` and `schemars` attributes.
macro_rules! wire_struct {
    (header $($rest:tt)*) => {
        $crate::describe::wire_struct!(@def None, $($rest)*);
    };
    (message $name:ident $($rest:tt)*) => {
        $crate::describe::wire_struct!(@def
            Some(concat!("xcav.v", $crate::version!(), ".", stringify!($name))),
            $name $($rest)*);
        impl $crate::Message for $name {
            const TYPE_NAME: &'static str =
                concat!("xcav.v", $crate::version!(), ".", stringify!($name));
            fn header(&self) -> &$crate::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::Header {
                &mut self.header
            }
        }
    };
    (@def $type_name:expr, $name:ident {
        $(#[doc = $doc:literal])*
        #[derive($($derive:tt)*)]
        $(#[$meta:meta])*
        fields {
            $(
                $(#[doc = $fdoc:literal])*
                $(#[serde($($serde:tt)*)])*
                $(#[schemars($($schemars:tt)*)])*
                $field:ident : $fty:ty,
            )*
        }
    }) => {
        $(#[doc = $doc])*
        #[derive($($derive)*)]
        $(#[$meta])*
        #[repr(C)]
        pub struct $name {
            $(
                $(#[doc = $fdoc])*
                $(#[serde($($serde)*)])*
                $(#[schemars($($schemars)*)])*
                pub $field: $fty,
            )*
        }

        impl $crate::describe::Described for $name {
            const LAYOUT: $crate::describe::Layout = $crate::describe::Layout {
                name: stringify!($name),
                type_name: $type_name,
                doc: concat!($($doc, "\n"),*),
                size: ::core::mem::size_of::<$name>(),
                align: ::core::mem::align_of::<$name>(),
                fields: &[$(
                    $crate::describe::Field {
                        name: stringify!($field),
                        offset: ::core::mem::offset_of!($name, $field),
                        ty: <$fty as $crate::describe::WireType>::TYPE,
                        doc: concat!($($fdoc, "\n"),*),
                    },
                )*],
            };
        }

        // SAFETY: `#[repr(C)]`, every field is itself `ZeroCopySend` (checked below), and the
        // type name is the contract's, shared by every language's definition of the layout.
        unsafe impl ::iceoryx2::prelude::ZeroCopySend for $name {
            unsafe fn type_name() -> &'static str {
                match $type_name {
                    Some(n) => n,
                    None => stringify!($name),
                }
            }
            fn __is_zero_copy_send(&self) {
                $( ::iceoryx2::prelude::ZeroCopySend::__is_zero_copy_send(&self.$field); )*
            }
        }
    };
}

/// Defines `pub const`s and a table of them for the generators.
macro_rules! wire_consts {
    ($table:ident: $( $(#[doc = $doc:literal])* pub const $name:ident : $ty:ident = $value:expr; )*) => {
        $( $(#[doc = $doc])* pub const $name: $ty = $value; )*

        /// Every constant of this group, for the generated documents and clients.
        pub const $table: &[$crate::describe::Constant] = &[$(
            $crate::describe::Constant {
                name: stringify!($name),
                ty: stringify!($ty),
                value: $name as u64,
                doc: concat!($($doc, "\n"),*),
            },
        )*];
    };
}

pub(crate) use {wire_consts, wire_struct};
