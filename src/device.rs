//! Runtime selection of the compute device.
//!
//! burn 0.22 picks its backend at run time through a [`Device`] value rather than a type
//! parameter, so every example and test in RoamFlow-rs chooses one from a string such as
//! `--device flex`. [`DeviceSpec`] is that string, parsed and validated: a device whose
//! cargo feature was not compiled in is reported as an error naming the feature.
//!
//! ```
//! use roamflow::device::DeviceSpec;
//!
//! let spec: DeviceSpec = "flex".parse().unwrap();
//! let device = spec.device(true).unwrap(); // with autodiff
//! assert!(device.is_autodiff());
//!
//! let err = DeviceSpec::parse("tpu").unwrap_err();
//! assert!(err.to_string().contains("flex"));
//! ```

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;

/// The devices RoamFlow-rs knows, as written on the command line.
pub const VALID_DEVICES: &str = "flex, ndarray, cuda[:N], wgpu";

/// A compute device chosen by name.
///
/// `flex` (the default) is burn's pure-Rust CPU backend and is always compiled in. The
/// others need the root package's cargo feature of the same name.
#[derive(Clone, Debug, Default, PartialEq, Eq, Hash)]
pub enum DeviceSpec {
    /// burn-flex, the CPU backend every default, test and benchmark runs on.
    #[default]
    Flex,
    /// burn-ndarray (deprecated in burn 0.22, kept for comparison). Feature `ndarray`.
    NdArray,
    /// A CUDA GPU by index. Feature `cuda`.
    Cuda(usize),
    /// The best WGPU adapter on this machine. Feature `wgpu`.
    Wgpu,
}

/// Why a device string could not be turned into a [`Device`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    /// The string names no device this crate knows.
    #[error("unknown device `{given}`: valid devices are {VALID_DEVICES}")]
    Unknown {
        /// What the user wrote.
        given: String,
    },
    /// `cuda:` followed by something that is not a GPU index.
    #[error(
        "invalid CUDA index in `{given}`: expected `cuda` or `cuda:N` with N a non-negative integer"
    )]
    BadIndex {
        /// What the user wrote.
        given: String,
    },
    /// The device exists but its cargo feature is off in this build.
    #[error(
        "device `{device}` is not compiled in: rebuild with `--features {feature}` (for example `cargo run --release --features {feature} ...`)"
    )]
    FeatureDisabled {
        /// The device as written.
        device: String,
        /// The cargo feature of the root package that enables it.
        feature: &'static str,
    },
}

impl DeviceSpec {
    /// Parses a device name: `flex`, `ndarray`, `cuda`, `cuda:N` or `wgpu` (case-insensitive).
    ///
    /// Parsing checks only the spelling; [`DeviceSpec::device`] checks that the backend is
    /// compiled in.
    pub fn parse(s: &str) -> Result<Self, DeviceError> {
        let lower = s.trim().to_ascii_lowercase();
        match lower.as_str() {
            "flex" => Ok(Self::Flex),
            "ndarray" => Ok(Self::NdArray),
            "cuda" => Ok(Self::Cuda(0)),
            "wgpu" => Ok(Self::Wgpu),
            _ => match lower.strip_prefix("cuda:") {
                Some(index) => index
                    .parse()
                    .map(Self::Cuda)
                    .map_err(|_| DeviceError::BadIndex {
                        given: s.to_string(),
                    }),
                None => Err(DeviceError::Unknown {
                    given: s.to_string(),
                }),
            },
        }
    }

    /// The cargo feature of the root package this device needs (`None` for Flex).
    pub fn required_feature(&self) -> Option<&'static str> {
        match self {
            Self::Flex => None,
            Self::NdArray => Some("ndarray"),
            Self::Cuda(_) => Some("cuda"),
            Self::Wgpu => Some("wgpu"),
        }
    }

    /// Whether this build can create the device.
    pub fn is_available(&self) -> bool {
        match self {
            Self::Flex => true,
            Self::NdArray => cfg!(feature = "ndarray"),
            Self::Cuda(_) => cfg!(feature = "cuda"),
            Self::Wgpu => cfg!(feature = "wgpu"),
        }
    }

    /// Creates the burn device, with reverse-mode autodiff when `autodiff` is true.
    pub fn device(&self, autodiff: bool) -> Result<Device, DeviceError> {
        let device = self.base_device()?;
        Ok(if autodiff { device.autodiff() } else { device })
    }

    fn base_device(&self) -> Result<Device, DeviceError> {
        if !self.is_available() {
            return Err(DeviceError::FeatureDisabled {
                device: self.to_string(),
                feature: self.required_feature().unwrap_or("flex"),
            });
        }
        match self {
            Self::Flex => Ok(Device::flex()),
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)] // kept selectable on purpose, see DESIGN.md
            Self::NdArray => Ok(Device::ndarray()),
            #[cfg(feature = "cuda")]
            Self::Cuda(index) => Ok(Device::cuda(*index)),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[allow(unreachable_patterns)] // reached only for backends compiled out
            _ => unreachable!("availability was checked above"),
        }
    }
}

impl FromStr for DeviceSpec {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Flex => write!(f, "flex"),
            Self::NdArray => write!(f, "ndarray"),
            Self::Cuda(index) => write!(f, "cuda:{index}"),
            Self::Wgpu => write!(f, "wgpu"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_valid_name() {
        assert_eq!(DeviceSpec::parse("flex").unwrap(), DeviceSpec::Flex);
        assert_eq!(DeviceSpec::parse(" FLEX ").unwrap(), DeviceSpec::Flex);
        assert_eq!(DeviceSpec::parse("ndarray").unwrap(), DeviceSpec::NdArray);
        assert_eq!(DeviceSpec::parse("cuda").unwrap(), DeviceSpec::Cuda(0));
        assert_eq!(DeviceSpec::parse("cuda:3").unwrap(), DeviceSpec::Cuda(3));
        assert_eq!(DeviceSpec::parse("wgpu").unwrap(), DeviceSpec::Wgpu);
        assert_eq!(DeviceSpec::default(), DeviceSpec::Flex);
    }

    #[test]
    fn display_round_trips() {
        for spec in [
            DeviceSpec::Flex,
            DeviceSpec::NdArray,
            DeviceSpec::Cuda(2),
            DeviceSpec::Wgpu,
        ] {
            assert_eq!(DeviceSpec::parse(&spec.to_string()).unwrap(), spec);
        }
    }

    #[test]
    fn unknown_device_lists_the_valid_ones() {
        let err = DeviceSpec::parse("tpu").unwrap_err();
        assert!(matches!(err, DeviceError::Unknown { .. }));
        let msg = err.to_string();
        for name in ["flex", "ndarray", "cuda", "wgpu"] {
            assert!(msg.contains(name), "`{msg}` does not list {name}");
        }
    }

    #[test]
    fn bad_cuda_index_is_an_error() {
        assert!(matches!(
            DeviceSpec::parse("cuda:x"),
            Err(DeviceError::BadIndex { .. })
        ));
        assert!(matches!(
            DeviceSpec::parse("cuda:-1"),
            Err(DeviceError::BadIndex { .. })
        ));
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn cuda_without_feature_names_the_feature() {
        let err = DeviceSpec::parse("cuda:0")
            .unwrap()
            .device(false)
            .unwrap_err();
        assert_eq!(
            err,
            DeviceError::FeatureDisabled {
                device: "cuda:0".into(),
                feature: "cuda"
            }
        );
        assert!(err.to_string().contains("--features cuda"));
    }

    #[cfg(not(feature = "ndarray"))]
    #[test]
    fn ndarray_without_feature_names_the_feature() {
        let err = DeviceSpec::NdArray.device(true).unwrap_err();
        assert!(err.to_string().contains("--features ndarray"));
    }

    #[test]
    fn flex_is_always_available_with_and_without_autodiff() {
        assert!(!DeviceSpec::Flex.device(false).unwrap().is_autodiff());
        assert!(DeviceSpec::Flex.device(true).unwrap().is_autodiff());
    }
}
