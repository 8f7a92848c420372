//! A `[map]` table: a ROS map_server map (a YAML file and its PGM or PNG image) read into
//! an occupancy grid ([`fleetsim_proto::geometry::Grid`]).
//!
//! The YAML is the flat form map_server writes: `key: value` lines (`#` comments), keys
//! `image`, `resolution`, `origin` ([x, y, θ]), `negate` (0 or 1), `occupied_thresh`,
//! `free_thresh` and optionally `mode` (`trinary` or `scale`; both read the same here).
//! `image` is relative to the YAML's directory. A pixel's occupancy is (255 − v)/255
//! (v/255 with `negate: 1`); above `occupied_thresh` the cell is occupied; every other
//! cell (free or unknown) is free.

use fleetsim_proto::geometry::{Grid, GRID_CELLS};
use fleetsim_proto::{ErrorCode, ProtoError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Largest map image file read.
pub const MAP_IMAGE_BYTES: u64 = 64 * 1024 * 1024;

/// The `[map]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapConfig {
    /// The map's YAML file (relative to the config file's directory).
    pub yaml: PathBuf,
}

/// A key the map's YAML must have.
fn missing(key: &str) -> ProtoError {
    ProtoError::new(ErrorCode::Schema, format!("no `{key}`"))
}

/// A value of the map out of its range.
fn bad(message: impl Into<String>) -> ProtoError {
    ProtoError::new(ErrorCode::OutOfRange, message)
}

/// A map file that cannot be read or decoded (missing, not `key: value` lines, not an
/// image).
fn unreadable(message: impl Into<String>) -> ProtoError {
    ProtoError::new(ErrorCode::Malformed, message)
}

impl MapConfig {
    /// Read the YAML and its image into a grid.
    pub fn load(&self) -> Result<Grid, ProtoError> {
        let text = std::fs::read_to_string(&self.yaml)
            .map_err(|e| unreadable(format!("map.yaml {:?}: {e}", self.yaml)))?;
        let dir = self.yaml.parent().unwrap_or(Path::new("."));
        let m = RosMap::parse(&text).map_err(|e| e.at(format!("map.yaml {:?}", self.yaml)))?;
        m.grid(&dir.join(&m.image))
    }
}

/// The fields of a map_server YAML.
#[derive(Debug, Clone, PartialEq)]
struct RosMap {
    image: PathBuf,
    resolution: f64,
    origin: [f64; 3],
    negate: bool,
    occupied_thresh: f64,
}

impl RosMap {
    /// The YAML map_server writes and reads: one `key: value` per line, `#` comments (at
    /// a line's start or after a space), a `---` document start, quoted strings, and
    /// `origin` as a flow list (`[x, y, θ]`) or a block list (`- x` lines under it). A key
    /// given twice is an error, as in YAML.
    fn parse(text: &str) -> Result<RosMap, ProtoError> {
        let (mut image, mut resolution, mut origin, mut negate, mut occupied) =
            (None, None, None, false, 0.65);
        let mut free = 0.196;
        let mut seen: Vec<String> = Vec::new();
        // A key whose value is a block list below it: its line and the items so far.
        let mut block: Option<(usize, Vec<String>)> = None;
        let lines: Vec<(usize, &str)> = text
            .lines()
            .enumerate()
            .map(|(n, raw)| (n + 1, uncommented(raw).trim_end()))
            .filter(|(_, l)| !l.trim().is_empty() && l.trim() != "---")
            .collect();
        let mut entries: Vec<(usize, String, String)> = Vec::new();
        for &(n, line) in &lines {
            if let Some(item) = line.trim_start().strip_prefix('-') {
                match &mut block {
                    Some((_, items)) if line.starts_with([' ', '-']) => {
                        items.push(item.trim().to_string());
                        continue;
                    }
                    _ => {
                        return Err(unreadable(format!(
                            "line {n}: {:?} is a list item without its key",
                            line.trim()
                        )))
                    }
                }
            }
            if let Some((at, items)) = block.take() {
                if let Some(last) = entries.last_mut().filter(|e| e.0 == at) {
                    last.2 = format!("[{}]", items.join(", "));
                }
            }
            let (key, value) = line.split_once(':').ok_or_else(|| {
                unreadable(format!("line {n}: {:?} is not `key: value`", line.trim()))
            })?;
            let (key, value) = (key.trim(), value.trim());
            if seen.iter().any(|k| k == key) {
                return Err(unreadable(format!("line {n}: `{key}` is given twice")));
            }
            seen.push(key.to_string());
            if value.is_empty() {
                block = Some((n, Vec::new()));
            }
            entries.push((n, key.to_string(), value.to_string()));
        }
        if let Some((at, items)) = block.take() {
            if let Some(last) = entries.last_mut().filter(|e| e.0 == at) {
                last.2 = format!("[{}]", items.join(", "));
            }
        }
        for (n, key, value) in &entries {
            let key = key.as_str();
            let at = |e: String| bad(format!("line {n}: {e}"));
            let value = unquoted(value);
            let number = |v: &str| -> Result<f64, ProtoError> {
                v.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| at(format!("`{key}` = {v:?} is not a finite number")))
            };
            match key {
                "image" => image = Some(PathBuf::from(value)),
                "resolution" => resolution = Some(number(value)?),
                "origin" => {
                    let inner = value
                        .strip_prefix('[')
                        .and_then(|v| v.strip_suffix(']'))
                        .ok_or_else(|| at(format!("`origin` = {value:?}: a list [x, y, θ]")))?;
                    let v: Vec<f64> = inner.split(',').map(number).collect::<Result<_, _>>()?;
                    let [x, y, th] = v[..] else {
                        return Err(at(format!("`origin` = {value:?}: three numbers [x, y, θ]")));
                    };
                    origin = Some([x, y, th]);
                }
                "negate" => negate = number(value)? != 0.0,
                "occupied_thresh" => occupied = number(value)?,
                "free_thresh" => free = number(value)?,
                "mode" if value == "trinary" || value == "scale" => {}
                "mode" => return Err(at(format!("`mode` = {value:?}: trinary or scale"))),
                other => {
                    return Err(ProtoError::new(
                        ErrorCode::UnknownField,
                        format!("line {n}: unknown key `{other}`"),
                    ))
                }
            }
        }
        if !(0.0..=1.0).contains(&free) || !(0.0..=1.0).contains(&occupied) || free > occupied {
            return Err(bad(format!(
                "thresholds: free_thresh {free} ≤ occupied_thresh {occupied}, both in [0, 1]"
            )));
        }
        Ok(RosMap {
            image: image.ok_or_else(|| missing("image"))?,
            resolution: resolution.ok_or_else(|| missing("resolution"))?,
            origin: origin.ok_or_else(|| missing("origin"))?,
            negate,
            occupied_thresh: occupied,
        })
    }

    fn grid(&self, image: &Path) -> Result<Grid, ProtoError> {
        let what = |e: &dyn std::fmt::Display| unreadable(format!("map image {image:?}: {e}"));
        let size = std::fs::metadata(image).map_err(|e| what(&e))?.len();
        if size > MAP_IMAGE_BYTES {
            return Err(ProtoError::new(
                ErrorCode::TooLarge,
                format!("map image {image:?}: {size} bytes; at most {MAP_IMAGE_BYTES}"),
            ));
        }
        let reader = image::ImageReader::open(image)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| what(&e))?;
        let (w, h) = reader.into_dimensions().map_err(|e| what(&e))?;
        if u64::from(w) * u64::from(h) > GRID_CELLS {
            return Err(ProtoError::new(
                ErrorCode::TooLarge,
                format!("map image {image:?}: {w} × {h} pixels; at most {GRID_CELLS}"),
            ));
        }
        let img = image::ImageReader::open(image)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| what(&e))?
            .decode()
            .map_err(|e| what(&e))?
            .to_rgb8();
        let mut cells = Vec::with_capacity(w as usize * h as usize);
        // Image rows run top down; grid rows bottom up.
        for row in (0..h).rev() {
            for col in 0..w {
                // map_server's value of a pixel: the mean of its colour channels
                // (grey images have one value in all three; alpha is not read).
                let [r, g, b] = img.get_pixel(col, row).0;
                let v = (f64::from(r) + f64::from(g) + f64::from(b)) / 3.0 / 255.0;
                let p = if self.negate { v } else { 1.0 - v };
                cells.push(p > self.occupied_thresh);
            }
        }
        let grid = Grid::from_cells(self.origin, self.resolution, w, &cells);
        grid.validate()?;
        Ok(grid)
    }
}

/// A YAML line without its comment: `#` starts one at the line's start or after
/// whitespace, outside quotes (`map#1.pgm` is a name).
fn uncommented(line: &str) -> &str {
    let mut quote = None;
    let mut prev = ' ';
    for (i, c) in line.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '#') if prev.is_whitespace() => return &line[..i],
            _ => {}
        }
        prev = c;
    }
    line
}

/// A scalar without the quotes around it, if it has them.
fn unquoted(v: &str) -> &str {
    for q in ['"', '\''] {
        if let Some(inner) = v.strip_prefix(q).and_then(|v| v.strip_suffix(q)) {
            return inner;
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_map_reads_as_its_image_says() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/maps");
        let g = MapConfig {
            yaml: dir.join("small.yaml"),
        }
        .load()
        .expect("the shipped map loads");
        assert_eq!((g.width, g.height), (200, 120));
        assert_eq!(g.resolution, 0.05);
        let cells = g.cells();
        // The border is occupied, the middle free (the picture: black frame, white floor).
        assert!(cells[0] && cells[199] && cells[119 * 200]);
        assert!(!cells[60 * 200 + 20]);
    }

    #[test]
    fn bad_yaml_is_an_error_naming_the_line() {
        use ErrorCode::*;
        for (text, code, says) in [
            (
                "image: a.pgm\nresolution: -\norigin: [0, 0, 0]\n",
                OutOfRange,
                "line 2",
            ),
            (
                "image: a.pgm\nresolution: 0.05\norigin: [0, 0]\n",
                OutOfRange,
                "three numbers",
            ),
            (
                "image: a.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: raw\n",
                OutOfRange,
                "trinary",
            ),
            (
                "image: a.pgm\nresolution: 0.05\norigin: [0, 0, 0]\ncolour: red\n",
                UnknownField,
                "line 4: unknown key",
            ),
            (
                "resolution: 0.05\norigin: [0, 0, 0]\n",
                Schema,
                "no `image`",
            ),
            ("image a.pgm\n", Malformed, "line 1"),
        ] {
            let e = RosMap::parse(text).expect_err(text);
            assert!(
                e.code == code && e.to_string().contains(says),
                "{text}: {e}"
            );
        }
        let missing = MapConfig {
            yaml: PathBuf::from("/nonexistent/map.yaml"),
        };
        assert_eq!(missing.load().expect_err("missing").code, Malformed);
    }

    #[test]
    fn the_yaml_forms_map_files_use_are_read() {
        let want = RosMap {
            image: PathBuf::from("map#1.pgm"),
            resolution: 0.05,
            origin: [-10.0, -2.5, 0.0],
            negate: false,
            occupied_thresh: 0.65,
        };
        for text in [
            // As a map saver writes it.
            "image: map#1.pgm\nmode: trinary\nresolution: 0.05\norigin: [-10, -2.5, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
            // A document start, comments, quotes and origin as a block list.
            "---\n# a map\nimage: \"map#1.pgm\"  # the picture\nresolution: 0.05\norigin:\n  - -10.0\n  - -2.5\n  - 0.0\n",
            "image: 'map#1.pgm'\norigin:\n- -10\n- -2.5\n- 0\nresolution: 0.05 # m\n",
        ] {
            assert_eq!(RosMap::parse(text).expect(text), want, "{text}");
        }
        for (text, says) in [
            (
                "image: a.pgm\nresolution: 0.05\nresolution: 0.1\norigin: [0, 0, 0]\n",
                "line 3: `resolution` is given twice",
            ),
            ("image: a.pgm\n- 1\n", "line 2"),
        ] {
            let e = RosMap::parse(text).expect_err(text);
            assert!(e.to_string().contains(says), "{text}: {e}");
        }
    }

    #[test]
    fn a_colour_pixel_reads_as_the_mean_of_its_channels() {
        let dir = std::env::temp_dir().join(format!("fleetsim-rgb-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let yaml = dir.join("m.yaml");
        std::fs::write(&yaml, "image: m.png\nresolution: 1\norigin: [0, 0, 0]\n").expect("yaml");
        // Black, white, green, red, blue: means 0, 255, 85, 85, 85; occupancy above 0.65
        // for all but white.
        let mut img = image::RgbImage::new(5, 1);
        for (x, px) in [
            [0, 0, 0],
            [255, 255, 255],
            [0, 255, 0],
            [255, 0, 0],
            [0, 0, 255],
        ]
        .into_iter()
        .enumerate()
        {
            img.put_pixel(x as u32, 0, image::Rgb(px));
        }
        img.save(dir.join("m.png")).expect("png");
        let g = MapConfig { yaml }.load().expect("map");
        assert_eq!(g.cells(), [true, false, true, true, true]);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn corrupt_and_oversized_images_are_errors() {
        let dir = std::env::temp_dir().join(format!("fleetsim-map-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let yaml = dir.join("m.yaml");
        std::fs::write(&yaml, "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n").expect("yaml");
        let map = MapConfig { yaml };
        // A header that promises more pixels than the limit: refused before decoding.
        std::fs::write(dir.join("m.pgm"), b"P5\n5000 5000\n255\n").expect("pgm");
        let e = map.load().expect_err("oversized");
        assert_eq!(e.code, ErrorCode::TooLarge, "{e}");
        // A header with too few pixels behind it.
        std::fs::write(dir.join("m.pgm"), b"P5\n10 10\n255\nabc").expect("pgm");
        let e = map.load().expect_err("corrupt").to_string();
        assert!(e.contains("m.pgm"), "{e}");
        // Not an image at all, or not there.
        std::fs::write(dir.join("m.pgm"), b"hello").expect("pgm");
        assert_eq!(
            map.load().expect_err("not an image").code,
            ErrorCode::Malformed
        );
        std::fs::remove_file(dir.join("m.pgm")).expect("pgm");
        assert_eq!(map.load().expect_err("no image").code, ErrorCode::Malformed);
        let _ = std::fs::remove_dir_all(dir);
    }
}
