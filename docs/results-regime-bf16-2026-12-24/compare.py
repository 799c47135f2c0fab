"""bf16 cells against the fp32 record's, seed by seed: python3 compare.py BF16_CELLS FP32_CELLS"""
import glob, json, os, sys

bf, fp = sys.argv[1], sys.argv[2]
print("| cell | bf16, test dB at each checkpoint | fp32 | bf16 - fp32 at the paper's end (test / val) | at each one's last checkpoint (test / val) | largest gap at a common checkpoint (test) |")
print("|---|---|---|---|---|---|")
for f in sorted(glob.glob(os.path.join(bf, "*.json"))):
    a = json.load(open(f))
    b = json.load(open(os.path.join(fp, os.path.basename(f))))
    ra = {r["paper_step"]: r for r in a["rows"]}
    rb = {r["paper_step"]: r for r in b["rows"]}
    end = 30000 if a["spec"]["method"] == "iterative" else 20000
    la, lb = a["rows"][-1], b["rows"][-1]
    common = sorted(set(ra) & set(rb))
    gap = max(common, key=lambda s: abs(ra[s]["psnr_test"] - rb[s]["psnr_test"]))
    fmt = lambda rows: ", ".join("%.2f" % r["psnr_test"] for r in rows)
    d = lambda x, y, k: "%+.3f" % (x[k] - y[k])
    print("| %s | %s | %s | %s / %s | %s / %s (paper steps %dk, %dk) | %+.2f at %dk |" % (
        a["spec"]["id"], fmt(a["rows"]), fmt(b["rows"]),
        d(ra[end], rb[end], "psnr_test"), d(ra[end], rb[end], "psnr_val"),
        d(la, lb, "psnr_test"), d(la, lb, "psnr_val"), la["paper_step"] // 1000, lb["paper_step"] // 1000,
        ra[gap]["psnr_test"] - rb[gap]["psnr_test"], gap // 1000))
