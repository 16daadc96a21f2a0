//! A wave file as the tools read it: TOML into [`wave::WaveFile`]
//! (unknown keys refused), each `points` segment's `file` — relative to
//! the wave file — read into its values, so what travels to the daemon or
//! into a simulation is the whole wave.

use std::path::Path;

use wave::{Segment, WaveFile};

use crate::client::set::{read_numbers, read_text};
use crate::error::Error;

pub fn read(path: &Path) -> Result<WaveFile, Error> {
    let text = read_text(path)?;
    let mut w: WaveFile = toml::from_str(&text).map_err(|e| Error::file(path, e))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    for axis in [&mut w.x, &mut w.y, &mut w.z].into_iter().flatten() {
        for seg in &mut axis.segments {
            if let Segment::Points { values_nm, file, .. } = seg
                && let Some(f) = file.take()
            {
                if !values_nm.is_empty() {
                    return Err(Error::file(
                        path,
                        format!("a points segment has values_nm and file '{f}': one of them"),
                    ));
                }
                *values_nm = read_numbers(&dir.join(f))?;
            }
        }
    }
    Ok(w)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use std::path::PathBuf;

    use piezod::config::{Config, Profile};

    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    #[test]
    fn every_example_wave_reads_compiles_and_passes_the_nanopositioners_limits() {
        let Profile::Nanopositioner(p) =
            Config::load(&root().join("deploy/nanopositioner-iic.toml")).unwrap().check().unwrap()
        else {
            panic!("not a nanopositioner profile")
        };
        let dir = root().join("examples/waves");
        let mut kinds = std::collections::BTreeSet::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_none_or(|e| e != "toml") {
                continue;
            }
            let file = read(&path).unwrap();
            let compiled = p.iic.wave(&file, p.common.rate.hz()).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(compiled.period_samples() > 0);
            for a in file.axis_waves().into_iter().flatten() {
                kinds.extend(a.segments.iter().map(Segment::kind));
            }
            if path.ends_with("raster-64.toml") {
                let c = compiled.clocks.unwrap();
                assert_eq!((c.pixels, c.lines, c.pixel_samples, c.width_samples), (64, 64, 3, 1));
            }
        }
        assert_eq!(kinds.into_iter().collect::<Vec<_>>(), ["line", "points", "ramp", "sine", "triangle"]);
    }

    /// The Python package encodes every example wave to the very numbers
    /// the tools send (`python/piezod/waves.py` against `wave::wire`).
    #[test]
    fn the_python_package_encodes_every_example_wave_as_the_tools_do() {
        let module = root().join("python/piezod/waves.py");
        let dir = root().join("examples/waves");
        let mut waves: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
        waves.retain(|p| p.extension().is_some_and(|e| e == "toml"));
        waves.sort();
        let script = format!(
            "import importlib.util, sys\n\
             spec = importlib.util.spec_from_file_location('waves', '{}')\n\
             m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n\
             for p in sys.argv[1:]:\n    print(' '.join(repr(v) for v in m.encode(m.read(p))))\n",
            module.display()
        );
        let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
        let out = std::process::Command::new(&python).arg("-c").arg(&script).args(&waves).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let lines: Vec<String> = String::from_utf8(out.stdout).unwrap().lines().map(str::to_owned).collect();
        assert_eq!(lines.len(), waves.len());
        for (path, line) in waves.iter().zip(lines) {
            let rust = wave::wire::encode(&read(path).unwrap()).unwrap();
            let python: Vec<f64> = line.split(' ').map(|v| v.parse().unwrap()).collect();
            assert_eq!(
                rust.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                python.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{}",
                path.display()
            );
        }
    }

    #[test]
    fn an_unknown_key_or_a_missing_points_file_is_refused_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("piezoctl-wave-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.toml");
        std::fs::write(
            &bad,
            "[x]\nsegments = [{ kind = \"line\", from_nm = 0.0, to_nm = 1.0, duration_s = 0.1, speed = 3 }]\n",
        )
        .unwrap();
        let e = read(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("unknown field `speed`"), "{e}");
        let sine = "[x]\nsegments = [{ kind = \"sine\", amplitude_nm = 1.0, frequency_hz = 5.0, duration_s = 1.0, gain = 2 }]\n";
        std::fs::write(&bad, sine).unwrap();
        let e = read(&bad).unwrap_err().to_string();
        assert!(e.contains("unknown field `gain`"), "{e}");
        std::fs::write(&bad, "[x]\nsegments = [{ kind = \"points\", file = \"none.txt\", dt_s = 0.001 }]\n").unwrap();
        let e = read(&bad).unwrap_err().to_string();
        assert!(e.contains("none.txt"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
