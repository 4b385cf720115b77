//! The `lmn` binary end to end: fit, predict, and error messages for bad CSV.
use std::process::Command;

fn lmn() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lmn"))
}

#[test]
fn fit_then_predict() {
    let dir = std::env::temp_dir().join(format!("lomonet-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut train = String::from("speed,accel,other,u\n");
    let mut test = String::from("accel,speed,u\n");
    for k in 0..400 {
        let s = (k as f64 * 0.37).sin();
        let a = (k as f64 * 0.11).cos();
        let u = 40.0 * s * s.abs() + 5.0 * a;
        train.push_str(&format!("{s},{a},7,{u}\n"));
        if k % 4 == 0 {
            test.push_str(&format!("{a},{s},{u}\n"));
        }
    }
    std::fs::write(dir.join("train.csv"), &train).unwrap();
    std::fs::write(dir.join("test.csv"), &test).unwrap();
    let model = dir.join("model.json");
    let out = lmn()
        .args(["fit", "--csv"])
        .arg(dir.join("train.csv"))
        .args([
            "--x",
            "speed,accel",
            "--z",
            "speed,accel",
            "--y",
            "u",
            "--max-models",
            "8",
        ])
        .args(["--smoothness", "1.2", "--meta", "cylinder=arm", "--out"])
        .arg(&model)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("(8 local models"));
    let out = lmn()
        .args(["predict", "--model"])
        .arg(&model)
        .arg("--csv")
        .arg(dir.join("test.csv"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let mut lines = stdout.lines();
    assert_eq!(lines.next(), Some("prediction"));
    let preds: Vec<f64> = lines.map(|l| l.parse().unwrap()).collect();
    assert_eq!(preds.len(), 100);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let rmse: f64 = stderr.split_whitespace().nth(1).unwrap().parse().unwrap();
    println!("cli: {stderr}");
    assert!(rmse < 0.3, "{stderr}");
    // Bad CSV: non-numeric cell names line and column.
    std::fs::write(dir.join("bad.csv"), "accel,speed\n0.1,0.2\n0.3,abc\n").unwrap();
    let out = lmn()
        .args(["predict", "--model"])
        .arg(&model)
        .arg("--csv")
        .arg(dir.join("bad.csv"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("line 3") && e.contains("column `speed`"), "{e}");
    // Missing column and empty file.
    std::fs::write(dir.join("miss.csv"), "accel\n0.1\n").unwrap();
    let out = lmn()
        .args(["predict", "--model"])
        .arg(&model)
        .arg("--csv")
        .arg(dir.join("miss.csv"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing column `speed`"));
    std::fs::write(dir.join("empty.csv"), "").unwrap();
    let out = lmn()
        .args(["fit", "--csv"])
        .arg(dir.join("empty.csv"))
        .args(["--x", "a", "--y", "u", "--out"])
        .arg(dir.join("m2.json"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("empty file"));
    std::fs::remove_dir_all(dir).unwrap();
}
