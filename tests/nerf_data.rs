//! The scene loader on the shipped scene and on each kind of bad input.

use std::path::{Path, PathBuf};

use nerf::{NerfError, Scene};

fn lego() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/lego_100")
}

#[test]
fn loads_the_shipped_scene() {
    let s = Scene::load(&lego(), "train", 1).unwrap();
    // lego_100: 70 train views of 100x100 (data/README.md).
    assert_eq!((s.len(), s.camera.width, s.camera.height), (70, 100, 100));
    // focal = 0.5 W / tan(0.5 camera_angle_x); camera_angle_x = 0.6911112070083618 for lego.
    let want = 0.5 * 100.0 / (0.5f32 * 0.691_111_2).tan();
    assert!((s.camera.focal - want).abs() < 1e-3, "focal {}", s.camera.focal);
    assert!(s
        .images
        .iter()
        .all(|im| im.len() == 100 * 100 * 3 && im.iter().all(|v| (0.0..=1.0).contains(v))));
    // Composited onto white: the corner pixel of a view is background.
    assert_eq!(&s.images[0][..3], &[1.0, 1.0, 1.0]);
    // All-white scores 9.50 dB on test (shared/peers/README.md).
    let t = Scene::load(&lego(), "test", 1).unwrap();
    assert!((t.white_psnr() - 9.50).abs() < 0.05, "white psnr {}", t.white_psnr());
    // Downscale by 2 halves the size and the focal.
    let h = Scene::load(&lego(), "val", 2).unwrap();
    assert_eq!((h.camera.width, h.len()), (50, 10));
    assert!((h.camera.focal - want / 2.0).abs() < 1e-3);
}

/// A copy of lego_100's val split (10 views) to break in one way.
fn scratch() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        lego().join("transforms_val.json"),
        dir.path().join("transforms_val.json"),
    )
    .unwrap();
    std::fs::create_dir(dir.path().join("val")).unwrap();
    for e in std::fs::read_dir(lego().join("val")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.path().join("val").join(e.file_name())).unwrap();
    }
    dir
}

fn err(dir: &Path, split: &str) -> NerfError {
    Scene::load(dir, split, 1).expect_err("bad input must fail")
}

#[test]
fn bad_inputs_name_the_problem() {
    let e = err(Path::new("/no/such/folder"), "train");
    assert!(
        matches!(e, NerfError::MissingFolder(_)) && e.to_string().contains("/no/such/folder"),
        "{e}"
    );

    let d = scratch();
    let e = err(d.path(), "train");
    assert!(
        matches!(e, NerfError::MissingSplit { .. }) && e.to_string().contains("transforms_train.json"),
        "{e}"
    );

    std::fs::write(
        d.path().join("transforms_val.json"),
        "{ \"camera_angle_x\": 0.69, \"frames\": [ ",
    )
    .unwrap();
    let e = err(d.path(), "val");
    assert!(
        matches!(e, NerfError::Json { .. }) && e.to_string().contains("transforms_val.json"),
        "{e}"
    );

    let d = scratch();
    let first = std::fs::read_dir(d.path().join("val"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    std::fs::remove_file(&first).unwrap();
    let e = err(d.path(), "val");
    assert!(
        matches!(e, NerfError::MissingImage(_)) && e.to_string().contains(first.file_name().unwrap().to_str().unwrap()),
        "{e}"
    );

    let d = scratch();
    let mut names: Vec<PathBuf> = std::fs::read_dir(d.path().join("val"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    image::RgbaImage::new(64, 64).save(&names[names.len() - 1]).unwrap();
    let e = err(d.path(), "val");
    assert!(matches!(e, NerfError::ImageSize { got_w: 64, .. }), "{e}");

    let d = scratch();
    let target = d.path().join("val").join(names[0].file_name().unwrap());
    std::fs::write(&target, b"not a png").unwrap();
    let e = err(d.path(), "val");
    assert!(matches!(e, NerfError::Image { .. }), "{e}");

    // A split with no frames names its file.
    let d = scratch();
    std::fs::write(
        d.path().join("transforms_val.json"),
        r#"{"camera_angle_x": 0.69, "frames": []}"#,
    )
    .unwrap();
    let e = err(d.path(), "val");
    assert!(
        matches!(e, NerfError::EmptySplit(_)) && e.to_string().contains("transforms_val.json"),
        "{e}"
    );

    // A downscale larger than the images (100 x 100) is refused, naming the image.
    let d = scratch();
    let e = Scene::load(d.path(), "val", 101).expect_err("no pixel would be left");
    assert!(
        e.to_string().contains("downscale 101 is larger than the 100x100 image"),
        "{e}"
    );
    assert_eq!(Scene::load(d.path(), "val", 100).unwrap().camera.width, 1);
}

/// A camera no image could come from is refused when the split loads, in one line naming
/// the file and the problem (checked to fail: with `check_cameras`' angle and finiteness
/// checks disabled, an angle of -1 loads with a focal length of -91.5, and 1e39, which
/// serde_json reads as an f32 infinity, with a NaN one; before this change a matrix of 3 rows
/// was a serde error naming no frame).
#[test]
fn impossible_cameras_are_refused() {
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(lego().join("transforms_val.json")).unwrap()).unwrap();
    let load = |edit: &dyn Fn(&mut serde_json::Value)| {
        let d = scratch();
        let mut j = json.clone();
        edit(&mut j);
        std::fs::write(d.path().join("transforms_val.json"), j.to_string()).unwrap();
        Scene::load(d.path(), "val", 1).map(|s| s.camera.focal)
    };
    // Just inside the bounds: accepted.
    for angle in [1e-3, 0.69, 3.1] {
        let f = load(&|j| j["camera_angle_x"] = angle.into()).unwrap();
        assert!(f.is_finite() && f > 0.0, "angle {angle}: focal {f}");
    }
    let angle = |a: f64| move |j: &mut serde_json::Value| j["camera_angle_x"] = a.into();
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(Edit, &str)> = vec![
        (
            Box::new(angle(-1.0)),
            "camera_angle_x is -1, expected a field of view in (0, pi)",
        ),
        (Box::new(angle(0.0)), "camera_angle_x is 0,"),
        (Box::new(angle(std::f64::consts::PI)), "camera_angle_x is 3.1415927,"),
        (Box::new(angle(7.0)), "camera_angle_x is 7,"),
        (
            Box::new(|j| j["frames"][3]["transform_matrix"].as_array_mut().unwrap().truncate(3)),
            "frame 3 ('./val/r_16'): transform_matrix has rows of lengths [4, 4, 4], expected 4 x 4",
        ),
        (
            Box::new(|j| {
                j["frames"][0]["transform_matrix"][2]
                    .as_array_mut()
                    .unwrap()
                    .push(1.0.into())
            }),
            "frame 0 ('./val/r_4'): transform_matrix has rows of lengths [4, 4, 5, 4]",
        ),
    ];
    // A number no f32 holds (1e39) is refused by the parser (serde_json's exact float
    // parsing), naming the file, before any camera check.
    for edit in [
        Box::new(angle(1e39)) as Edit,
        Box::new(|j: &mut serde_json::Value| j["frames"][5]["transform_matrix"][1][2] = 1e39.into()),
    ] {
        let e = load(&*edit).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, NerfError::Json { .. }) && msg.contains("transforms_val.json") && msg.contains("out of range"),
            "{msg}"
        );
    }
    for (edit, want) in cases {
        let e = load(&*edit).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, NerfError::Camera { .. }), "{msg}");
        assert!(
            msg.contains("transforms_val.json") && msg.contains(want),
            "{msg}\nwant: {want}"
        );
        assert!(!msg.contains('\n'), "one line: {msg}");
    }
}

#[test]
fn a_scene_cannot_be_built_without_views_or_with_parts_that_disagree() {
    use nerf::data::ray::Camera;
    let camera = Camera {
        width: 2,
        height: 1,
        focal: 1.0,
    };
    let pose = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 4.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let img = vec![0.5; 6];
    let err = |r: nerf::Result<nerf::Scene>| r.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(nerf::Scene::new(camera, vec![pose], vec![img.clone()], 2.0, 6.0).is_ok());
    assert!(err(nerf::Scene::new(camera, vec![], vec![], 2.0, 6.0)).contains("no views"));
    assert!(
        err(nerf::Scene::new(camera, vec![pose, pose], vec![img.clone()], 2.0, 6.0)).contains("2 poses for 1 images")
    );
    assert!(err(nerf::Scene::new(camera, vec![pose], vec![vec![0.5; 5]], 2.0, 6.0)).contains("has 5 values"));
    assert!(err(nerf::Scene::new(camera, vec![pose], vec![vec![f32::NAN; 6]], 2.0, 6.0)).contains("non-finite"));
    assert!(err(nerf::Scene::new(camera, vec![pose], vec![img], 6.0, 2.0)).contains("bounds"));
}
