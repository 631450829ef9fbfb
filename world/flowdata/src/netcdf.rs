//! CF-convention NetCDF records (compiled with the cargo feature `netcdf`, which links the
//! system NetCDF library): `read` a file of surface velocities into a `GriddedFlow`, and
//! `write` one, so the project can make its own samples (`write_tank`, used by
//! `harness flow synth-tank --format netcdf`).
//!
//! What the reader looks for, and what it does with it:
//! - **velocity**: the variables whose `standard_name` is `eastward_sea_water_velocity` or
//!   `x_sea_water_velocity` (u) and `northward_sea_water_velocity` or `y_sea_water_velocity`
//!   (v), each also with a `surface_` prefix; variable names do not matter. Units `m/s`
//!   (`m s-1` and the like; none means m/s) or `cm/s`. Packed values are unpacked with
//!   `scale_factor` and `add_offset`;
//! - **coordinates**: every dimension of u needs a 1-D coordinate variable (the variable named
//!   like the dimension), except dimensions of length 1. x and y are `projection_x_coordinate`
//!   and `projection_y_coordinate` (or `axis` X/Y, or the names `x`, `y`, or the last two
//!   dimensions, with units of length: m, km, cm), or `longitude` and `latitude` in degrees,
//!   which are projected to metres with a local equirectangular projection about the grid's
//!   centre (lon0, lat0): x = R cos(lat0) (lon - lon0), y = R (lat - lat0), R = 6371 km, so a
//!   regular lon/lat grid stays a regular grid and eastward and northward stay x and y (good
//!   for the few kilometres a swarm covers; distortion grows with the square of the extent).
//!   The time axis (`standard_name` time, `axis` T, or units `... since ...`) is in seconds,
//!   minutes, hours or days since a reference; frame times become seconds from the first
//!   frame (the reference date itself is not used). A vertical axis (`axis` Z, a `positive`
//!   attribute, `depth`, `height`, `altitude` or an `ocean_..._coordinate`) is cut at the
//!   level nearest the surface (its coordinate nearest zero), which the report names. Without
//!   a time axis the record is steady: one frame at t = 0. The dimensions may come in any
//!   order;
//! - **order**: a strictly decreasing axis (a north-to-south latitude, a reversed time) is
//!   flipped with its data, and the report names it; any other non-monotone coordinate is an
//!   error;
//! - **missing values**: a value equal to `_FillValue` (the type's default fill if that is
//!   absent, for floating-point variables), to one of `missing_value`, to the scenario's
//!   `fill_value`, outside `valid_min`/`valid_max`/`valid_range`, or NaN, in u or v, makes the
//!   vector missing; it is filled from its neighbours exactly as `piv::read` does
//!   (`piv::fill_missing`), and the report counts it. A frame with no valid vector is an error.
//!   Land in an ocean model is such a fill value, so it is filled too; cut the record to the
//!   water if that matters.
//!
//! Every error names the file and the variable or attribute (`var:attr`, as `ncdump` shows
//! it) and what to change. The reader never panics on a file. It does not read groups,
//! 2-D (curvilinear) coordinates or staggered (Arakawa C) grids: u and v must share their
//! dimensions.

use std::path::{Path, PathBuf};

use netcdf::{AttributeValue, Extent, Variable};

use world::gridded::{After, Frame, GridError, GriddedFlow, Outside};

/// The Earth's mean radius (m), for the local projection of longitude and latitude.
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// The netCDF default fill value of a double (`NC_FILL_DOUBLE`), which `write` uses.
pub const FILL_DOUBLE: f64 = 9.969_209_968_386_869e36;

/// The netCDF default fill value of a float (`NC_FILL_FLOAT`).
const FILL_FLOAT: f32 = 9.969_21e36;

/// The standard names of u and v, in the order they are looked for.
const EASTWARD: [&str; 4] =
    ["eastward_sea_water_velocity", "x_sea_water_velocity", "surface_eastward_sea_water_velocity", "surface_x_sea_water_velocity"];
const NORTHWARD: [&str; 4] =
    ["northward_sea_water_velocity", "y_sea_water_velocity", "surface_northward_sea_water_velocity", "surface_y_sea_water_velocity"];

/// How to read a NetCDF record.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NetcdfOptions {
    /// A value that stands for "no measurement" besides the file's own fill values.
    pub fill_value: Option<f64>,
    pub outside: Outside,
    pub after: After,
}

/// What reading found.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ReadReport {
    pub frames: usize,
    pub nx: usize,
    pub ny: usize,
    /// Vectors that were missing (fill value, missing value, NaN, out of the valid range)
    /// and were filled from neighbours.
    pub filled: usize,
    /// The variables read as u and v.
    pub u: String,
    pub v: String,
    /// The coordinate variables that were strictly decreasing and were flipped, with the data.
    pub flipped: Vec<String>,
    /// The vertical level taken: the variable, the index and its coordinate value.
    pub level: Option<(String, usize, f64)>,
    /// For longitude/latitude coordinates, the centre (lon0, lat0) in degrees of the projection.
    pub centre: Option<(f64, f64)>,
}

/// A reading failure: it names the file and the variable (or `variable:attribute`), what is
/// wrong and what to change.
#[derive(Debug, thiserror::Error)]
pub enum NetcdfError {
    /// The file does not exist, cannot be read, or is not NetCDF.
    #[error("cannot open `{}`: {message}", path.display())]
    Open { path: PathBuf, message: String },
    /// No variable has a standard name of the eastward (or northward) velocity.
    #[error(
        "`{}` has no {component} velocity: no variable has standard_name {}; add that attribute to the {component} velocity variable (e.g. `ncatted -a standard_name,VAR,o,c,{} FILE`); the file has: {found}",
        path.display(),
        wanted.join(", "),
        wanted.first().copied().unwrap_or_default()
    )]
    NoVelocity { path: PathBuf, component: &'static str, wanted: &'static [&'static str], found: String },
    /// Two variables claim the same velocity component.
    #[error("`{}`: variables `{first}` and `{second}` are both a {component} velocity (standard_name); keep one of them (remove the other's standard_name)", path.display())]
    Ambiguous { path: PathBuf, component: &'static str, first: String, second: String },
    /// u and v are not on the same dimensions.
    #[error("`{}`: the velocity variables `{u}{u_dims}` and `{v}{v_dims}` have different dimensions; u and v must share one grid and time axis (regrid a staggered grid to its cell centres)", path.display())]
    Shape { path: PathBuf, u: String, v: String, u_dims: String, v_dims: String },
    /// A variable (a coordinate, a dimension's axis) that cannot be used as it is.
    #[error("`{}` variable `{variable}`: {message}", path.display())]
    Variable { path: PathBuf, variable: String, message: String },
    /// An attribute that cannot be used as it is.
    #[error("`{}` attribute `{variable}:{attribute}`: {message}", path.display())]
    Attribute { path: PathBuf, variable: String, attribute: String, message: String },
    /// A coordinate that is neither strictly increasing nor strictly decreasing.
    #[error(
        "`{}` coordinate `{variable}` is not monotone (at index {index}: {value} after {previous}, against the direction it started in); the grid must be ordered with no repeated node: sort or regrid the record",
        path.display()
    )]
    NotMonotone { path: PathBuf, variable: String, index: usize, previous: f64, value: f64 },
    /// A frame in which every vector is missing.
    #[error(
        "`{}` variables `{u}`/`{v}`: frame {frame} (t = {t} s from the first) has no valid vector to fill the missing ones from (every value is a fill or missing value, NaN or out of the valid range); drop that time step",
        path.display()
    )]
    NoValid { path: PathBuf, u: String, v: String, frame: usize, t: f64 },
    /// The NetCDF library could not read a variable.
    #[error("`{}` variable `{variable}`: cannot read it: {source}", path.display())]
    Read {
        path: PathBuf,
        variable: String,
        #[source]
        source: netcdf::Error,
    },
    /// What was read is no flow (`GriddedFlow::new` refused it).
    #[error("`{}` does not make a flow: {source}", path.display())]
    Grid {
        path: PathBuf,
        #[source]
        source: GridError,
    },
}

/// A writing failure, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum WriteNetcdfError {
    /// The file exists: an earlier record is never overwritten.
    #[error("`{}` already exists; choose another path or remove it", path.display())]
    Exists { path: PathBuf },
    /// The record is inconsistent (a frame's length, the missing masks).
    #[error("cannot write `{}`: {message}", path.display())]
    Record { path: PathBuf, message: String },
    /// The NetCDF library failed.
    #[error("cannot write {what} to `{}`: {source}", path.display())]
    Netcdf {
        path: PathBuf,
        what: String,
        #[source]
        source: netcdf::Error,
    },
}

/// A text attribute, if the variable has it as text.
fn text(var: &Variable, name: &str) -> Option<String> {
    match var.attribute_value(name)? {
        Ok(AttributeValue::Str(s)) => Some(s),
        Ok(AttributeValue::Strs(s)) => Some(s.join("")),
        _ => None,
    }
}

/// The numbers of an attribute (one or many, any numeric type).
fn numbers(value: AttributeValue) -> Option<Vec<f64>> {
    use AttributeValue as A;
    let many: Vec<f64> = match value {
        A::Uchars(v) => v.into_iter().map(f64::from).collect(),
        A::Schars(v) => v.into_iter().map(f64::from).collect(),
        A::Ushorts(v) => v.into_iter().map(f64::from).collect(),
        A::Shorts(v) => v.into_iter().map(f64::from).collect(),
        A::Uints(v) => v.into_iter().map(f64::from).collect(),
        A::Ints(v) => v.into_iter().map(f64::from).collect(),
        A::Ulonglongs(v) => v.into_iter().map(|x| x as f64).collect(),
        A::Longlongs(v) => v.into_iter().map(|x| x as f64).collect(),
        A::Floats(v) => v.into_iter().map(f64::from).collect(),
        A::Doubles(v) => v,
        A::Str(_) | A::Strs(_) => return None,
        single => vec![f64::try_from(single).ok()?],
    };
    Some(many)
}

/// How a variable's stored values become physical ones and which of them are missing.
struct Packing {
    scale: f64,
    offset: f64,
    /// Stored values that mean "no value".
    fills: Vec<f64>,
    /// The valid range of stored values.
    valid: (f64, f64),
}

impl Packing {
    fn of(path: &Path, var: &Variable, extra_fill: Option<f64>) -> Result<Packing, NetcdfError> {
        let name = var.name();
        let attr = |attribute: &str| -> Result<Option<Vec<f64>>, NetcdfError> {
            let Some(value) = var.attribute_value(attribute) else { return Ok(None) };
            let bad = |message: &str| NetcdfError::Attribute {
                path: path.to_path_buf(),
                variable: name.clone(),
                attribute: attribute.to_string(),
                message: message.to_string(),
            };
            let value = value.map_err(|e| bad(&format!("cannot read it: {e}")))?;
            let values = numbers(value).ok_or_else(|| bad("is not a number; CF wants a number of the variable's type"))?;
            Ok(Some(values))
        };
        let one = |attribute: &str| -> Result<Option<f64>, NetcdfError> {
            match attr(attribute)? {
                None => Ok(None),
                Some(v) if v.len() == 1 && v[0].is_finite() => Ok(Some(v[0])),
                Some(v) => Err(NetcdfError::Attribute {
                    path: path.to_path_buf(),
                    variable: name.clone(),
                    attribute: attribute.to_string(),
                    message: format!("is {v:?}; it must be one finite number"),
                }),
            }
        };
        let scale = one("scale_factor")?.unwrap_or(1.0);
        let offset = one("add_offset")?.unwrap_or(0.0);
        let mut fills = Vec::new();
        match attr("_FillValue")? {
            Some(f) => fills.extend(f),
            None => match var.vartype() {
                netcdf::types::NcVariableType::Float(netcdf::types::FloatType::F64) => fills.push(FILL_DOUBLE),
                netcdf::types::NcVariableType::Float(netcdf::types::FloatType::F32) => fills.push(f64::from(FILL_FLOAT)),
                _ => {}
            },
        }
        fills.extend(attr("missing_value")?.unwrap_or_default());
        fills.extend(extra_fill);
        let mut valid = (f64::NEG_INFINITY, f64::INFINITY);
        if let Some(r) = attr("valid_range")? {
            if r.len() != 2 {
                return Err(NetcdfError::Attribute {
                    path: path.to_path_buf(),
                    variable: name,
                    attribute: "valid_range".into(),
                    message: format!("is {r:?}; it must be two numbers, the least and the greatest valid value"),
                });
            }
            valid = (r[0], r[1]);
        }
        if let Some(lo) = one("valid_min")? {
            valid.0 = lo;
        }
        if let Some(hi) = one("valid_max")? {
            valid.1 = hi;
        }
        Ok(Packing { scale, offset, fills, valid })
    }

    /// The physical value of a stored one, or None if it stands for no value.
    fn unpack(&self, raw: f64) -> Option<f64> {
        if raw.is_nan() || self.fills.contains(&raw) || raw < self.valid.0 || raw > self.valid.1 {
            return None;
        }
        let value = raw * self.scale + self.offset;
        value.is_finite().then_some(value)
    }
}

/// Metres per unit of a length unit.
fn metres_per(units: &str) -> Option<f64> {
    match units.trim().to_lowercase().as_str() {
        "m" | "metre" | "metres" | "meter" | "meters" => Some(1.0),
        "km" | "kilometre" | "kilometres" | "kilometer" | "kilometers" => Some(1000.0),
        "cm" | "centimetre" | "centimetres" | "centimeter" | "centimeters" => Some(0.01),
        _ => None,
    }
}

/// (m/s) per unit of a velocity unit: a length (m, cm, km) per second, written `m/s`,
/// `m s-1`, `m.s-1`, `m s**-1`, `m s^-1` or `metres per second`.
fn metres_per_second(units: &str) -> Option<f64> {
    let u = units.trim().to_lowercase().replace("**", "").replace('^', "").replace(['.', '*'], " ");
    let u = u.split_whitespace().collect::<Vec<_>>().join(" ");
    let (length, per) = match u.split_once('/') {
        Some((l, t)) => (l.trim(), t.trim()),
        None => match u.strip_suffix(" per second") {
            Some(l) => (l, "s"),
            None => u.rsplit_once(' ').map(|(l, t)| (l, t.strip_suffix("-1").unwrap_or("?")))?,
        },
    };
    matches!(per, "s" | "sec" | "second" | "seconds").then(|| metres_per(length)).flatten()
}

/// Seconds per unit of a CF time unit (`<unit> since <date>`, or a bare unit).
fn seconds_per(units: &str) -> Option<f64> {
    let lower = units.trim().to_lowercase();
    let unit = lower.split(" since ").next().unwrap_or("").trim();
    match unit {
        "s" | "sec" | "secs" | "second" | "seconds" => Some(1.0),
        "min" | "mins" | "minute" | "minutes" => Some(60.0),
        "h" | "hr" | "hrs" | "hour" | "hours" => Some(3600.0),
        "d" | "day" | "days" => Some(86400.0),
        _ => None,
    }
}

/// Longitude units (`degrees_east` and CF's other spellings).
fn is_east(units: &str) -> bool {
    matches!(units.trim().to_lowercase().as_str(), "degrees_east" | "degree_east" | "degrees_e" | "degree_e" | "degreese" | "degreee")
}

/// Latitude units (`degrees_north` and CF's other spellings).
fn is_north(units: &str) -> bool {
    matches!(units.trim().to_lowercase().as_str(), "degrees_north" | "degree_north" | "degrees_n" | "degree_n" | "degreesn" | "degreen")
}

/// What a dimension of the velocity variables is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    Time,
    /// x or y, in metres per unit (`None`: degrees of longitude or latitude).
    X(Option<f64>),
    Y(Option<f64>),
    /// A length of either axis, to be told apart by position.
    Length(f64),
    /// A vertical axis: cut at the level nearest the surface.
    Level,
    /// Length 1 and no coordinate: index 0.
    Single,
}

/// One dimension of the velocity variables: its role, its length and its coordinate values
/// as stored.
#[derive(Debug)]
struct Dim {
    name: String,
    len: usize,
    role: Role,
    values: Vec<f64>,
}

/// The role of a coordinate variable from its attributes and name.
fn role_of(path: &Path, var: &Variable) -> Result<Option<Role>, NetcdfError> {
    let standard = text(var, "standard_name").unwrap_or_default().trim().to_lowercase();
    let axis = text(var, "axis").unwrap_or_default().trim().to_uppercase();
    let units = text(var, "units").unwrap_or_default();
    let name = var.name().to_lowercase();
    let length = |default: Option<f64>| -> Result<f64, NetcdfError> {
        if units.trim().is_empty() {
            return default.ok_or_else(|| NetcdfError::Attribute {
                path: path.to_path_buf(),
                variable: var.name(),
                attribute: "units".into(),
                message: "is missing; give the coordinate units (m, km, cm, or degrees_east/degrees_north)".into(),
            });
        }
        metres_per(&units).ok_or_else(|| NetcdfError::Attribute {
            path: path.to_path_buf(),
            variable: var.name(),
            attribute: "units".into(),
            message: format!("is `{units}`, not a length this reader knows (m, km, cm) nor degrees_east/degrees_north"),
        })
    };
    if standard == "time" || axis == "T" || units.to_lowercase().contains(" since ") {
        return Ok(Some(Role::Time));
    }
    if standard == "longitude" || is_east(&units) {
        return Ok(Some(Role::X(None)));
    }
    if standard == "latitude" || is_north(&units) {
        return Ok(Some(Role::Y(None)));
    }
    if standard == "projection_x_coordinate" {
        return Ok(Some(Role::X(Some(length(Some(1.0))?))));
    }
    if standard == "projection_y_coordinate" {
        return Ok(Some(Role::Y(Some(length(Some(1.0))?))));
    }
    let vertical = ["depth", "height", "altitude", "height_above_mean_sea_level"];
    if axis == "Z"
        || var.attribute("positive").is_some()
        || vertical.contains(&standard.as_str())
        || (standard.starts_with("ocean_") && standard.ends_with("_coordinate"))
    {
        return Ok(Some(Role::Level));
    }
    if metres_per(&units).is_some() {
        let m = length(None)?;
        let x_name = ["x", "xc", "easting"].contains(&name.as_str());
        let y_name = ["y", "yc", "northing"].contains(&name.as_str());
        return Ok(Some(match () {
            () if axis == "X" || x_name => Role::X(Some(m)),
            () if axis == "Y" || y_name => Role::Y(Some(m)),
            () => Role::Length(m),
        }));
    }
    Ok(None)
}

/// The values of a 1-D coordinate variable as physical numbers (unpacked); an error for a
/// missing or non-finite one.
fn coordinate_values(path: &Path, var: &Variable) -> Result<Vec<f64>, NetcdfError> {
    let raw =
        var.get_values::<f64, _>(..).map_err(|source| NetcdfError::Read { path: path.to_path_buf(), variable: var.name(), source })?;
    let packing = Packing::of(path, var, None)?;
    raw.iter()
        .enumerate()
        .map(|(k, &r)| {
            packing.unpack(r).ok_or_else(|| NetcdfError::Variable {
                path: path.to_path_buf(),
                variable: var.name(),
                message: format!("value {k} ({r}) is missing or not finite; every coordinate needs a value"),
            })
        })
        .collect()
}

/// Is the sequence increasing (false: decreasing, to be flipped)? An error if it is neither.
fn direction(path: &Path, variable: &str, c: &[f64]) -> Result<bool, NetcdfError> {
    if c.len() < 2 {
        return Ok(true);
    }
    let up = c[1] > c[0];
    for k in 1..c.len() {
        let ok = if up { c[k] > c[k - 1] } else { c[k] < c[k - 1] };
        if !ok {
            return Err(NetcdfError::NotMonotone {
                path: path.to_path_buf(),
                variable: variable.to_string(),
                index: k,
                previous: c[k - 1],
                value: c[k],
            });
        }
    }
    Ok(up)
}

/// The one variable whose standard name is among `wanted`.
fn velocity_variable<'f>(
    path: &Path,
    file: &'f netcdf::File,
    component: &'static str,
    wanted: &'static [&'static str],
) -> Result<Variable<'f>, NetcdfError> {
    let mut found: Option<Variable<'f>> = None;
    for var in file.variables() {
        let standard = text(&var, "standard_name").unwrap_or_default();
        if !wanted.contains(&standard.trim()) {
            continue;
        }
        if let Some(first) = &found {
            return Err(NetcdfError::Ambiguous { path: path.to_path_buf(), component, first: first.name(), second: var.name() });
        }
        found = Some(var);
    }
    found.ok_or_else(|| {
        let listing: Vec<String> = file
            .variables()
            .map(|v| match text(&v, "standard_name") {
                Some(s) => format!("`{}` ({s})", v.name()),
                None => format!("`{}` (no standard_name)", v.name()),
            })
            .collect();
        let found = if listing.is_empty() { "no variables".to_string() } else { listing.join(", ") };
        NetcdfError::NoVelocity { path: path.to_path_buf(), component, wanted, found }
    })
}

fn dims_text(var: &Variable) -> String {
    let d: Vec<String> = var.dimensions().iter().map(|d| format!("{} = {}", d.name(), d.len())).collect();
    format!("({})", d.join(", "))
}

/// The roles of the velocity variables' dimensions, with their coordinate values.
fn dimensions(path: &Path, file: &netcdf::File, u: &Variable) -> Result<Vec<Dim>, NetcdfError> {
    let mut dims = Vec::new();
    for d in u.dimensions() {
        let (name, len) = (d.name(), d.len());
        let coordinate = file.variable(&name).filter(|c| c.dimensions().len() == 1 && c.dimensions()[0].name() == name);
        let role = match &coordinate {
            Some(c) => role_of(path, c)?,
            None => None,
        };
        let role = match role {
            Some(r) => r,
            None if len == 1 => Role::Single,
            None => {
                let what = if coordinate.is_some() {
                    "its coordinate variable says neither x, y, time nor depth (give it a standard_name: projection_x_coordinate, projection_y_coordinate, longitude, latitude, time or depth, and units)"
                } else {
                    "it has no coordinate variable (a 1-D variable of the same name); the reader needs 1-D x/y (m) or longitude/latitude (degrees) coordinates and a time axis; 2-D (curvilinear) coordinates are not read: regrid onto a regular grid first"
                };
                return Err(NetcdfError::Variable {
                    path: path.to_path_buf(),
                    variable: u.name(),
                    message: format!("dimension `{name}` (length {len}): {what}"),
                });
            }
        };
        let values = match &coordinate {
            Some(c) if role != Role::Single => coordinate_values(path, c)?,
            _ => vec![0.0; len],
        };
        dims.push(Dim { name, len, role, values });
    }
    // Lengths of no stated axis: the later dimension is x (CF orders them T, Z, Y, X).
    let has = |dims: &[Dim], f: fn(Role) -> bool| dims.iter().any(|d| f(d.role));
    for k in (0..dims.len()).rev() {
        if let Role::Length(m) = dims[k].role {
            if !has(&dims, |r| matches!(r, Role::X(_))) {
                dims[k].role = Role::X(Some(m));
            } else if !has(&dims, |r| matches!(r, Role::Y(_))) {
                dims[k].role = Role::Y(Some(m));
            }
        }
    }
    for (what, pick) in [
        ("x", (|r| matches!(r, Role::X(_))) as fn(Role) -> bool),
        ("y", |r| matches!(r, Role::Y(_))),
        ("time", |r| r == Role::Time),
        ("vertical", |r| r == Role::Level),
    ] {
        let these: Vec<&str> = dims.iter().filter(|d| pick(d.role)).map(|d| d.name.as_str()).collect();
        if these.len() > 1 {
            return Err(NetcdfError::Variable {
                path: path.to_path_buf(),
                variable: u.name(),
                message: format!("dimensions {these:?} are all a {what} axis; give each coordinate variable its own standard_name or axis"),
            });
        }
        if these.is_empty() && (what == "x" || what == "y") {
            return Err(NetcdfError::Variable {
                path: path.to_path_buf(),
                variable: u.name(),
                message: format!(
                    "no dimension {} is a {what} axis; its coordinate variable needs standard_name projection_{what}_coordinate (units m) or {}",
                    dims_text(u),
                    if what == "x" { "longitude (degrees_east)" } else { "latitude (degrees_north)" }
                ),
            });
        }
    }
    if let Some(d) = dims.iter().find(|d| matches!(d.role, Role::Length(_))) {
        return Err(NetcdfError::Variable {
            path: path.to_path_buf(),
            variable: d.name.clone(),
            message: "has units of length but is neither the x nor the y axis; give it axis = \"X\" or \"Y\", or a standard_name".into(),
        });
    }
    Ok(dims)
}

/// Read a CF NetCDF record into a flow (see the module's documentation).
pub fn read(path: &Path, options: &NetcdfOptions) -> Result<(GriddedFlow, ReadReport), NetcdfError> {
    let open = |message: String| NetcdfError::Open { path: path.to_path_buf(), message };
    std::fs::metadata(path).map_err(|e| open(format!("{e}; check the path")))?;
    let file = netcdf::open(path).map_err(|e| open(format!("{e}; is it a NetCDF file?")))?;
    let u = velocity_variable(path, &file, "eastward", &EASTWARD)?;
    let v = velocity_variable(path, &file, "northward", &NORTHWARD)?;
    let names = |var: &Variable| -> Vec<(String, usize)> { var.dimensions().iter().map(|d| (d.name(), d.len())).collect() };
    if names(&u) != names(&v) {
        return Err(NetcdfError::Shape {
            path: path.to_path_buf(),
            u: u.name(),
            v: v.name(),
            u_dims: dims_text(&u),
            v_dims: dims_text(&v),
        });
    }
    let dims = dimensions(path, &file, &u)?;
    let mut report = ReadReport { u: u.name(), v: v.name(), ..ReadReport::default() };

    // Coordinates: direction, units, projection.
    let find = |pick: fn(Role) -> bool| dims.iter().position(|d| pick(d.role));
    let (Some(ix), Some(iy)) = (find(|r| matches!(r, Role::X(_))), find(|r| matches!(r, Role::Y(_)))) else {
        return Err(NetcdfError::Variable { path: path.to_path_buf(), variable: u.name(), message: "no x or y axis".into() });
    };
    let it = find(|r| r == Role::Time);
    let iz = find(|r| r == Role::Level);
    let mut flip = vec![false; dims.len()];
    for (k, d) in dims.iter().enumerate() {
        if matches!(d.role, Role::X(_) | Role::Y(_) | Role::Time) {
            flip[k] = !direction(path, &d.name, &d.values)?;
            if flip[k] {
                report.flipped.push(d.name.clone());
            }
        }
    }
    let ordered = |k: usize| -> Vec<f64> {
        let mut c = dims[k].values.clone();
        if flip[k] {
            c.reverse();
        }
        c
    };
    let (mut x, mut y) = (ordered(ix), ordered(iy));
    if x.len() < 2 || y.len() < 2 {
        return Err(NetcdfError::Grid { path: path.to_path_buf(), source: GridError::TooSmall { nx: x.len(), ny: y.len() } });
    }
    match (dims[ix].role, dims[iy].role) {
        (Role::X(Some(mx)), Role::Y(Some(my))) => {
            x.iter_mut().for_each(|c| *c *= mx);
            y.iter_mut().for_each(|c| *c *= my);
        }
        (Role::X(None), Role::Y(None)) => {
            let lon0 = (x[0] + x[x.len() - 1]) / 2.0;
            let lat0 = (y[0] + y[y.len() - 1]) / 2.0;
            if !(-90.0..=90.0).contains(&y[0]) || !(-90.0..=90.0).contains(&y[y.len() - 1]) {
                return Err(NetcdfError::Variable {
                    path: path.to_path_buf(),
                    variable: dims[iy].name.clone(),
                    message: format!("latitudes run from {} to {}, outside [-90, 90]", y[0], y[y.len() - 1]),
                });
            }
            let k = EARTH_RADIUS_M * std::f64::consts::PI / 180.0;
            x.iter_mut().for_each(|c| *c = k * lat0.to_radians().cos() * (*c - lon0));
            y.iter_mut().for_each(|c| *c = k * (*c - lat0));
            report.centre = Some((lon0, lat0));
        }
        _ => {
            return Err(NetcdfError::Variable {
                path: path.to_path_buf(),
                variable: u.name(),
                message: format!(
                    "`{}` and `{}` mix a length with degrees; x and y must both be projection coordinates (m) or longitude and latitude",
                    dims[ix].name, dims[iy].name
                ),
            });
        }
    }
    let times: Vec<f64> = match it {
        Some(k) => {
            let var = file.variable(&dims[k].name);
            let units = var.as_ref().and_then(|v| text(v, "units")).unwrap_or_default();
            let factor = seconds_per(&units).ok_or_else(|| NetcdfError::Attribute {
                path: path.to_path_buf(),
                variable: dims[k].name.clone(),
                attribute: "units".into(),
                message: format!(
                    "is `{units}`; CF time units are `seconds since 2000-01-01` (or minutes, hours, days): months and years have no fixed length"
                ),
            })?;
            let t = ordered(k);
            t.iter().map(|&c| (c - t[0]) * factor).collect()
        }
        None => vec![0.0],
    };
    let level = iz.map(|k| {
        let d = &dims[k];
        let nearest = (0..d.len).min_by(|&a, &b| d.values[a].abs().total_cmp(&d.values[b].abs())).unwrap_or(0);
        report.level = Some((d.name.clone(), nearest, d.values.get(nearest).copied().unwrap_or(0.0)));
        nearest
    });

    // The data: every time, one level, the whole grid, in the file's dimension order.
    let extents: Vec<Extent> = dims
        .iter()
        .map(|d| match d.role {
            Role::Level => {
                let l = level.unwrap_or(0);
                Extent::from(l..l + 1)
            }
            Role::Single => Extent::from(0..1),
            _ => Extent::from(0..d.len),
        })
        .collect();
    let counts: Vec<usize> = dims.iter().map(|d| if matches!(d.role, Role::Level | Role::Single) { 1 } else { d.len }).collect();
    let mut strides = vec![1usize; dims.len()];
    for k in (0..dims.len().saturating_sub(1)).rev() {
        strides[k] = strides[k + 1] * counts[k + 1];
    }
    let velocity_factor = |var: &Variable| -> Result<f64, NetcdfError> {
        match text(var, "units") {
            None => Ok(1.0),
            Some(units) => metres_per_second(&units).ok_or_else(|| NetcdfError::Attribute {
                path: path.to_path_buf(),
                variable: var.name(),
                attribute: "units".into(),
                message: format!("is `{units}`; a velocity in m/s (`m s-1`) or cm/s is needed"),
            }),
        }
    };
    let fu = velocity_factor(&u)?;
    let fv = velocity_factor(&v)?;
    let (pu, pv) = (Packing::of(path, &u, options.fill_value)?, Packing::of(path, &v, options.fill_value)?);
    let get = |var: &Variable| {
        var.get_values::<f64, _>(extents.clone()).map_err(|source| NetcdfError::Read {
            path: path.to_path_buf(),
            variable: var.name(),
            source,
        })
    };
    let (ru, rv) = (get(&u)?, get(&v)?);
    let (nx, ny, nt) = (x.len(), y.len(), times.len());
    let index = |k: usize, n: usize, stride: usize| if flip[k] { (dims[k].len - 1 - n) * stride } else { n * stride };
    let mut frames = Vec::with_capacity(nt);
    for (n, &t) in times.iter().enumerate() {
        let base = it.map_or(0, |k| index(k, n, strides[k]));
        let mut uu = vec![0.0; nx * ny];
        let mut vv = vec![0.0; nx * ny];
        let mut missing = vec![false; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let q = base + index(iy, j, strides[iy]) + index(ix, i, strides[ix]);
                let k = j * nx + i;
                match (ru.get(q).and_then(|&r| pu.unpack(r)), rv.get(q).and_then(|&r| pv.unpack(r))) {
                    (Some(a), Some(b)) => {
                        uu[k] = a * fu;
                        vv[k] = b * fv;
                    }
                    _ => missing[k] = true,
                }
            }
        }
        report.filled += missing.iter().filter(|m| **m).count();
        let mut missing_v = missing.clone();
        if !crate::piv::fill_missing(&mut uu, &mut missing, nx, ny) || !crate::piv::fill_missing(&mut vv, &mut missing_v, nx, ny) {
            return Err(NetcdfError::NoValid { path: path.to_path_buf(), u: u.name(), v: v.name(), frame: n, t });
        }
        frames.push(Frame { t, u: uu, v: vv });
    }
    report.frames = nt;
    report.nx = nx;
    report.ny = ny;
    let flow = GriddedFlow::new(x, y, frames, options.outside, options.after)
        .map_err(|source| NetcdfError::Grid { path: path.to_path_buf(), source })?;
    Ok((flow, report))
}

/// What `write` puts into a file: a grid, frames on it (as `GriddedFlow` holds them: index
/// `j * nx + i`), which vectors are missing, and global attributes.
#[derive(Debug, Clone, Copy)]
pub struct Record<'a> {
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub frames: &'a [Frame],
    /// Per frame, the vectors with no measurement: written as the fill value.
    pub missing: Option<&'a [Vec<bool>]>,
    /// Global attributes besides `Conventions` (`title`, `source`, `comment`, ...).
    pub attributes: &'a [(&'a str, &'a str)],
}

impl<'a> Record<'a> {
    /// A flow's grid and frames, nothing missing.
    pub fn of_flow(flow: &'a GriddedFlow) -> Record<'a> {
        Record { x: flow.x(), y: flow.y(), frames: flow.frames(), missing: None, attributes: &[] }
    }
}

/// Write a record as a CF-1.8 NetCDF file (classic format with 64-bit offsets, readable by
/// every NetCDF tool): dimensions `time`, `y`, `x`; coordinates `x` and `y` in metres
/// (projection_x/y_coordinate) and `time` in seconds since 2000-01-01 (the frames' times);
/// `u` and `v` (x/y_sea_water_velocity, m/s, time x y x, f64, so they read back bit for bit)
/// with `FILL_DOUBLE` as `_FillValue` for missing vectors. Refuses to overwrite a file.
pub fn write(path: &Path, record: &Record) -> Result<(), WriteNetcdfError> {
    let (nx, ny) = (record.x.len(), record.y.len());
    let bad = |message: String| WriteNetcdfError::Record { path: path.to_path_buf(), message };
    for (k, f) in record.frames.iter().enumerate() {
        if f.u.len() != nx * ny || f.v.len() != nx * ny {
            return Err(bad(format!("frame {k} has {} u and {} v values for a {nx} x {ny} grid", f.u.len(), f.v.len())));
        }
        if let Some(m) = record.missing.and_then(|m| m.get(k))
            && m.len() != nx * ny
        {
            return Err(bad(format!("frame {k}'s missing mask has {} entries for a {nx} x {ny} grid", m.len())));
        }
    }
    if record.missing.is_some_and(|m| m.len() != record.frames.len()) {
        return Err(bad("the missing masks are not one per frame".into()));
    }
    if path.exists() {
        return Err(WriteNetcdfError::Exists { path: path.to_path_buf() });
    }
    let nc = |what: &str| {
        let what = what.to_string();
        move |source| WriteNetcdfError::Netcdf { path: path.to_path_buf(), what: what.clone(), source }
    };
    let options = netcdf::Options::NOCLOBBER | netcdf::Options::_64BIT_OFFSET;
    let mut file = netcdf::create_with(path, options).map_err(nc("the file"))?;
    file.add_attribute("Conventions", "CF-1.8").map_err(nc("the global attributes"))?;
    for (name, value) in record.attributes {
        file.add_attribute(name, *value).map_err(nc("the global attributes"))?;
    }
    file.add_dimension("time", record.frames.len()).map_err(nc("the dimensions"))?;
    file.add_dimension("y", ny).map_err(nc("the dimensions"))?;
    file.add_dimension("x", nx).map_err(nc("the dimensions"))?;
    let coordinates = [
        ("time", [("standard_name", "time"), ("long_name", "time"), ("units", "seconds since 2000-01-01 00:00:00"), ("axis", "T")]),
        ("y", [("standard_name", "projection_y_coordinate"), ("long_name", "y (up)"), ("units", "m"), ("axis", "Y")]),
        ("x", [("standard_name", "projection_x_coordinate"), ("long_name", "x (east)"), ("units", "m"), ("axis", "X")]),
    ];
    for (name, attributes) in coordinates {
        let what = format!("variable `{name}`");
        let mut var = file.add_variable::<f64>(name, &[name]).map_err(nc(&what))?;
        for (a, value) in attributes {
            var.put_attribute(a, value).map_err(nc(&what))?;
        }
        if name == "time" {
            var.put_attribute("calendar", "standard").map_err(nc(&what))?;
        }
    }
    for (name, standard, long) in [("u", "x_sea_water_velocity", "velocity along x"), ("v", "y_sea_water_velocity", "velocity along y")] {
        let what = format!("variable `{name}`");
        let mut var = file.add_variable::<f64>(name, &["time", "y", "x"]).map_err(nc(&what))?;
        var.put_attribute("_FillValue", FILL_DOUBLE).map_err(nc(&what))?;
        for (a, value) in [("standard_name", standard), ("long_name", long), ("units", "m/s")] {
            var.put_attribute(a, value).map_err(nc(&what))?;
        }
    }
    // A classic-format file takes its data only out of define mode.
    file.enddef().map_err(nc("the definitions"))?;
    let times: Vec<f64> = record.frames.iter().map(|f| f.t).collect();
    for (name, values) in [("time", &times[..]), ("y", record.y), ("x", record.x)] {
        let what = format!("variable `{name}`");
        let mut var = file.variable_mut(name).ok_or_else(|| nc(&what)(netcdf::Error::NotFound(name.to_string())))?;
        var.put_values(values, ..).map_err(nc(&what))?;
    }
    for name in ["u", "v"] {
        let what = format!("variable `{name}`");
        let mut all = Vec::with_capacity(record.frames.len() * nx * ny);
        for (k, f) in record.frames.iter().enumerate() {
            let values = if name == "u" { &f.u } else { &f.v };
            let mask = record.missing.and_then(|m| m.get(k));
            all.extend(values.iter().enumerate().map(|(q, &c)| if mask.is_some_and(|m| m[q]) { FILL_DOUBLE } else { c }));
        }
        let mut var = file.variable_mut(name).ok_or_else(|| nc(&what)(netcdf::Error::NotFound(name.to_string())))?;
        var.put_values(&all, ..).map_err(nc(&what))?;
    }
    file.close().map_err(nc("the file"))
}

/// Write the SYNTHETIC tank record (`tank::TankRecord`) as a CF NetCDF file: the frames as
/// measured, its flagged (spurious) vectors as fill values, so a reader fills them from their
/// neighbours exactly as `TankRecord::flow` does; every parameter and the word SYNTHETIC in
/// the global attributes.
pub fn write_tank(path: &Path, record: &crate::tank::TankRecord) -> Result<(), WriteNetcdfError> {
    let params = serde_json::to_string(&record.params).unwrap_or_default();
    let p = &record.params;
    let title = format!(
        "SYNTHETIC tank record: {} x {} counter-rotating gyres in a {} m square tank, {n} x {n} nodes at {} Hz for {} s",
        p.cols,
        p.rows,
        p.side_m,
        p.rate_hz,
        p.duration_s,
        n = p.nodes
    );
    let attributes = [
        ("title", title.as_str()),
        ("synthetic", "true"),
        ("source", "gyreswarm `harness flow synth-tank --format netcdf` (world/flowdata/src/tank.rs); generated, not measured"),
        (
            "comment",
            "SYNTHETIC stand-in for the tank PIV data of Mallory et al. (2013), Case III, which is not public. \
             x and y in m with y up; u and v in m/s; spurious vectors are fill values.",
        ),
        ("gyreswarm_tank_params", params.as_str()),
    ];
    let record = Record { x: &record.x, y: &record.y, frames: &record.frames, missing: Some(&record.flags), attributes: &attributes };
    write(path, &record)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tank::TankParams;
    use cellmap::Point;
    use world::Flow;

    /// The shipped sample's parameters (tests/data/README.txt).
    fn sample_params() -> TankParams {
        TankParams { nodes: 9, duration_s: 2.0, seed: 4, ..TankParams::default() }
    }

    fn sample_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/tank-small.nc")
    }

    #[test]
    fn the_shipped_sample_reads_back_as_the_tank_record_it_was_made_from() {
        let record = sample_params().generate().expect("record");
        let (flow, report) = read(&sample_path(), &NetcdfOptions::default()).expect("read the sample");
        assert_eq!(flow, record.flow(Outside::Zero, After::Hold).expect("flow"), "bit for bit");
        assert_eq!((report.frames, report.nx, report.ny), (15, 9, 9));
        assert_eq!(report.filled, record.flags.iter().flatten().filter(|f| **f).count());
        assert_eq!((report.u.as_str(), report.v.as_str()), ("u", "v"));
        let file = netcdf::open(sample_path()).expect("open");
        let title = file.attribute("title").and_then(|a| a.value().ok());
        assert!(matches!(title, Some(AttributeValue::Str(t)) if t.starts_with("SYNTHETIC")));
    }

    #[test]
    fn a_written_flow_reads_back_bit_for_bit() {
        let dir = tempfile::tempdir().expect("tempdir");
        let record = TankParams { nodes: 7, duration_s: 1.0, ..TankParams::default() }.generate().expect("record");
        let flow = record.flow(Outside::Clamp, After::Loop).expect("flow");
        let path = dir.path().join("flow.nc");
        write(&path, &Record::of_flow(&flow)).expect("write");
        let options = NetcdfOptions { outside: Outside::Clamp, after: After::Loop, ..NetcdfOptions::default() };
        let (back, report) = read(&path, &options).expect("read");
        assert_eq!(back, flow);
        assert_eq!(report.filled, 0);
        assert!(report.flipped.is_empty() && report.level.is_none() && report.centre.is_none());
        let e = write(&path, &Record::of_flow(&flow)).expect_err("exists");
        assert!(e.to_string().contains("already exists"), "{e}");
        // The tank with its flagged vectors as fill values: filled as the record's own flow.
        let tank = dir.path().join("tank.nc");
        write_tank(&tank, &record).expect("write the tank");
        let (back, report) = read(&tank, &NetcdfOptions::default()).expect("read");
        assert_eq!(back, record.flow(Outside::Zero, After::Hold).expect("flow"));
        assert_eq!(report.filled, record.flags.iter().flatten().filter(|f| **f).count());
    }

    /// One 2-D or 3-D variable of a test file: name, type-specific values, attributes.
    enum Values {
        F64(Vec<f64>),
        I16(Vec<i16>),
    }

    struct Var<'a> {
        name: &'a str,
        dims: &'a [&'a str],
        values: Values,
        attributes: Vec<(&'a str, AttributeValue)>,
    }

    fn var<'a>(name: &'a str, dims: &'a [&'a str], values: Vec<f64>, attributes: &[(&'a str, &'a str)]) -> Var<'a> {
        let attributes = attributes.iter().map(|(k, v)| (*k, AttributeValue::Str(v.to_string()))).collect();
        Var { name, dims, values: Values::F64(values), attributes }
    }

    /// A classic-format file of the given dimensions and variables. Classic, because netCDF
    /// 4.9.0 (Debian's) has HDF5 print diagnostics to stderr when a netCDF-4 file is opened on
    /// a thread other than the one that first used the library, as test threads are
    /// (Unidata/netcdf-c#2674); the end-to-end tests read a netCDF-4 file in the harness's
    /// main thread.
    fn file(dir: &Path, name: &str, dims: &[(&str, usize)], vars: Vec<Var>) -> PathBuf {
        let path = dir.join(name);
        let mut f = netcdf::create_with(&path, netcdf::Options::_64BIT_OFFSET).expect("create");
        for (d, n) in dims {
            f.add_dimension(d, *n).expect("dimension");
        }
        for v in &vars {
            let mut nv = match &v.values {
                Values::F64(_) => f.add_variable::<f64>(v.name, v.dims),
                Values::I16(_) => f.add_variable::<i16>(v.name, v.dims),
            }
            .expect("variable");
            for (k, a) in &v.attributes {
                nv.put_attribute(k, a.clone()).expect("attribute");
            }
        }
        f.enddef().expect("end of definitions");
        for v in vars {
            let mut nv = f.variable_mut(v.name).expect("defined");
            match v.values {
                Values::F64(x) => nv.put_values(&x, ..),
                Values::I16(x) => nv.put_values(&x, ..),
            }
            .expect("values");
        }
        path
    }

    const X: &[(&str, &str)] = &[("standard_name", "projection_x_coordinate"), ("units", "m")];
    const Y: &[(&str, &str)] = &[("standard_name", "projection_y_coordinate"), ("units", "m")];
    const T: &[(&str, &str)] = &[("standard_name", "time"), ("units", "hours since 2020-01-01")];
    const U: &[(&str, &str)] = &[("standard_name", "eastward_sea_water_velocity"), ("units", "m s-1")];
    const V: &[(&str, &str)] = &[("standard_name", "northward_sea_water_velocity"), ("units", "m s-1")];

    /// u = 1 + x + 10 y + 100 t_index, v = -u, on x = 0, 1, 2 and y = 0, 5 (m), times in hours.
    fn field(nt: usize) -> (Vec<f64>, Vec<f64>) {
        let mut u = Vec::new();
        for k in 0..nt {
            for j in 0..2 {
                for i in 0..3 {
                    u.push(1.0 + i as f64 + 10.0 * j as f64 + 100.0 * k as f64);
                }
            }
        }
        let v = u.iter().map(|c| -c).collect();
        (u, v)
    }

    fn basic<'a>(u: Vec<f64>, v: Vec<f64>) -> Vec<Var<'a>> {
        vec![
            var("time", &["time"], vec![6.0, 7.5], T),
            var("y", &["y"], vec![0.0, 5.0], Y),
            var("x", &["x"], vec![0.0, 1.0, 2.0], X),
            var("water_u", &["time", "y", "x"], u, U),
            var("water_v", &["time", "y", "x"], v, V),
        ]
    }

    const DIMS: &[(&str, usize)] = &[("time", 2), ("y", 2), ("x", 3)];

    #[test]
    fn variables_are_found_by_standard_name_and_times_are_seconds_from_the_first_frame() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (u, v) = field(2);
        let path = file(dir.path(), "a.nc", DIMS, basic(u, v));
        let (flow, report) = read(&path, &NetcdfOptions::default()).expect("read");
        assert_eq!((report.u.as_str(), report.v.as_str(), report.frames), ("water_u", "water_v", 2));
        assert_eq!(flow.frames()[1].t, 1.5 * 3600.0);
        assert_eq!(flow.velocity(Point::new(2.0, 5.0), 0.0), Point::new(13.0, -13.0));
        assert_eq!(flow.velocity(Point::new(2.0, 5.0), 5400.0), Point::new(113.0, -113.0));
    }

    #[test]
    fn longitude_latitude_is_projected_and_a_decreasing_axis_is_flipped() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (u, v) = field(2);
        let lon = &[("standard_name", "longitude"), ("units", "degrees_east")];
        let lat = &[("standard_name", "latitude"), ("units", "degrees_north")];
        // Latitude north to south, as many products store it.
        let vars = vec![
            var("time", &["time"], vec![6.0, 7.5], T),
            var("lat", &["lat"], vec![45.01, 45.0], lat),
            var("lon", &["lon"], vec![-30.02, -30.01, -30.0], lon),
            var("u", &["time", "lat", "lon"], u, U),
            var("v", &["time", "lat", "lon"], v, V),
        ];
        let path = file(dir.path(), "ll.nc", &[("time", 2), ("lat", 2), ("lon", 3)], vars);
        let (flow, report) = read(&path, &NetcdfOptions::default()).expect("read");
        assert_eq!(report.flipped, vec!["lat".to_string()]);
        let (lon0, lat0) = report.centre.expect("projected");
        assert!((lon0 + 30.01).abs() < 1e-12 && (lat0 - 45.005).abs() < 1e-12);
        let deg = EARTH_RADIUS_M * std::f64::consts::PI / 180.0;
        let dx = deg * 45.005f64.to_radians().cos() * 0.01;
        let (x, y) = (flow.x(), flow.y());
        assert!((x[0] + dx).abs() < 1e-6 && x[1].abs() < 1e-9 && (x[2] - dx).abs() < 1e-6, "{x:?}");
        assert!((y[0] + deg * 0.005).abs() < 1e-6 && (y[1] - deg * 0.005).abs() < 1e-6, "{y:?}");
        // The file's first row (45.01 N) is now the top row.
        assert_eq!(flow.frames()[0].u[3..6], [1.0, 2.0, 3.0]);
        assert_eq!(flow.frames()[0].u[0..3], [11.0, 12.0, 13.0]);
    }

    #[test]
    fn packed_values_are_unpacked_and_fill_values_are_filled_and_counted() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (u, v) = field(2);
        // u stored as short: u = 0.5 * s + 1, s = 2 (u - 1); node 1 of frame 0 is the fill.
        let mut s: Vec<i16> = u.iter().map(|c| (2.0 * (c - 1.0)) as i16).collect();
        s[1] = -32767;
        let mut v = v;
        v[9] = f64::NAN;
        v[10] = -999.0;
        let mut vars = basic(vec![], v);
        vars[3] = Var {
            name: "water_u",
            dims: &["time", "y", "x"],
            values: Values::I16(s),
            attributes: vec![
                ("standard_name", AttributeValue::Str("x_sea_water_velocity".into())),
                ("scale_factor", AttributeValue::Double(0.5)),
                ("add_offset", AttributeValue::Double(1.0)),
                ("_FillValue", AttributeValue::Short(-32767)),
            ],
        };
        vars[4].attributes.push(("missing_value", AttributeValue::Double(-999.0)));
        let path = file(dir.path(), "packed.nc", DIMS, vars);
        let (flow, report) = read(&path, &NetcdfOptions::default()).expect("read");
        assert_eq!(report.filled, 3, "one fill value in u, a NaN and a missing value in v");
        let f0 = &flow.frames()[0];
        assert_eq!(f0.u[0], 1.0);
        assert_eq!(f0.u[5], 13.0, "unpacked: 1 + 2 + 10");
        // Node (1, 0) is filled with the mean of (0, 0), (2, 0) and (1, 1).
        assert_eq!(f0.u[1], (1.0 + 3.0 + 12.0) / 3.0);
        assert_eq!(f0.v[1], -(1.0 + 3.0 + 12.0) / 3.0);
        // Frame 1's nodes (0, 1) and (1, 1) are missing: (0, 1) first gets (0, 0) alone,
        // (1, 1) gets (1, 0) and (2, 1).
        let f1 = &flow.frames()[1];
        assert_eq!((f1.v[3], f1.v[4]), (-101.0, -(102.0 + 113.0) / 2.0));
        // The scenario's fill value is one more.
        let options = NetcdfOptions { fill_value: Some(-1.0), ..NetcdfOptions::default() };
        assert_eq!(read(&path, &options).expect("read").1.filled, 4);
    }

    #[test]
    fn a_depth_axis_is_cut_at_the_surface_and_a_steady_record_is_one_frame() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (u, v) = field(2);
        // Two depth levels, stored deepest first; level 1 (depth 0.5 m) is the surface.
        let depth = &[("standard_name", "depth"), ("units", "m"), ("positive", "down")];
        let surface = u.clone();
        let deep: Vec<f64> = u.iter().map(|c| c * 1000.0).collect();
        let stack =
            |a: &[f64], b: &[f64]| -> Vec<f64> { (0..2).flat_map(|k| [&a[k * 6..k * 6 + 6], &b[k * 6..k * 6 + 6]].concat()).collect() };
        let vars = vec![
            var("time", &["time"], vec![0.0, 1.0], T),
            var("depth", &["depth"], vec![10.0, 0.5], depth),
            var("y", &["y"], vec![0.0, 5.0], Y),
            var("x", &["x"], vec![0.0, 1.0, 2.0], X),
            var("u", &["time", "depth", "y", "x"], stack(&deep, &surface), U),
            var("v", &["time", "depth", "y", "x"], stack(&deep, &v), V),
        ];
        let path = file(dir.path(), "z.nc", &[("time", 2), ("depth", 2), ("y", 2), ("x", 3)], vars);
        let (flow, report) = read(&path, &NetcdfOptions::default()).expect("read");
        assert_eq!(report.level, Some(("depth".to_string(), 1, 0.5)));
        assert_eq!(flow.frames()[1].u, surface[6..12]);
        // (y, x) only: steady.
        let vars = vec![
            var("y", &["y"], vec![0.0, 5.0], Y),
            var("x", &["x"], vec![0.0, 1.0, 2.0], X),
            var("u", &["y", "x"], u[..6].to_vec(), U),
            var("v", &["y", "x"], v[..6].to_vec(), V),
        ];
        let path = file(dir.path(), "steady.nc", &[("y", 2), ("x", 3)], vars);
        let (flow, report) = read(&path, &NetcdfOptions::default()).expect("read");
        assert_eq!((report.frames, flow.frames()[0].t), (1, 0.0));
        assert_eq!(flow.velocity(Point::new(1.0, 0.0), 100.0), Point::new(2.0, -2.0));
    }

    #[test]
    fn bad_files_are_refused_naming_the_file_and_the_variable() {
        let dir = tempfile::tempdir().expect("tempdir");
        let o = NetcdfOptions::default();
        let expect = |path: &Path, parts: &[&str]| {
            let e = read(path, &o).expect_err("refused").to_string();
            for p in parts {
                assert!(e.contains(p), "`{p}` missing from: {e}");
            }
        };
        expect(&dir.path().join("nowhere.nc"), &["nowhere.nc", "cannot open"]);
        let text = dir.path().join("text.nc");
        std::fs::write(&text, "not netcdf").expect("write");
        expect(&text, &["text.nc", "NetCDF"]);

        let (u, v) = field(2);
        let mut vars = basic(u.clone(), v.clone());
        vars[3].attributes.clear();
        let path = file(dir.path(), "nou.nc", DIMS, vars);
        expect(&path, &["nou.nc", "no eastward velocity", "eastward_sea_water_velocity", "`water_u` (no standard_name)"]);

        let mut vars = basic(u.clone(), v.clone());
        vars[4] = var("water_v", &["time", "x", "y"], v.clone(), V);
        let path = file(dir.path(), "shape.nc", &[("time", 2), ("y", 2), ("x", 3)], vars);
        expect(&path, &["shape.nc", "`water_u(time = 2, y = 2, x = 3)`", "`water_v(time = 2, x = 3, y = 2)`", "different dimensions"]);

        let mut vars = basic(u.clone(), v.clone());
        vars[2] = var("x", &["x"], vec![0.0, 2.0, 1.0], X);
        let path = file(dir.path(), "order.nc", DIMS, vars);
        expect(&path, &["order.nc", "coordinate `x`", "not monotone", "index 2"]);

        let mut vars = basic(u.clone(), v.clone());
        let mut all_nan = v.clone();
        all_nan[6..12].fill(f64::NAN);
        vars[4] = var("water_v", &["time", "y", "x"], all_nan, V);
        let path = file(dir.path(), "empty.nc", DIMS, vars);
        expect(&path, &["empty.nc", "`water_u`/`water_v`", "frame 1", "no valid vector"]);

        let mut vars = basic(u.clone(), v.clone());
        vars[0] = var("time", &["time"], vec![0.0, 1.0], &[("standard_name", "time"), ("units", "months since 2000-01-01")]);
        let path = file(dir.path(), "months.nc", DIMS, vars);
        expect(&path, &["months.nc", "`time:units`", "months since"]);

        let mut vars = basic(u.clone(), v.clone());
        vars[3] = var("water_u", &["time", "y", "x"], u.clone(), &[("standard_name", "eastward_sea_water_velocity"), ("units", "knots")]);
        let path = file(dir.path(), "knots.nc", DIMS, vars);
        expect(&path, &["knots.nc", "`water_u:units`", "knots"]);

        let mut vars = basic(u.clone(), v);
        vars.remove(2);
        let path = file(dir.path(), "nox.nc", DIMS, vars);
        expect(&path, &["nox.nc", "`water_u`", "dimension `x`", "no coordinate variable"]);
    }

    #[test]
    fn the_units_of_velocity_and_time_are_recognised() {
        for (u, want) in
            [("m/s", 1.0), ("m s-1", 1.0), ("m s**-1", 1.0), ("m.s-1", 1.0), ("cm/s", 0.01), ("cm s-1", 0.01), ("meters per second", 1.0)]
        {
            assert_eq!(metres_per_second(u), Some(want), "{u}");
        }
        for u in ["knots", "m", "s", "m/h", "degrees"] {
            assert_eq!(metres_per_second(u), None, "{u}");
        }
        assert_eq!(seconds_per("seconds since 2000-01-01 00:00:00"), Some(1.0));
        assert_eq!(seconds_per("days since 1950-01-01"), Some(86400.0));
        assert_eq!(seconds_per("years since 1950-01-01"), None);
    }
}
