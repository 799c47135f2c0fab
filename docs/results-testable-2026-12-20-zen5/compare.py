# Seed-0 cells of the Zen 5 run against the Zen 3 record: every row's PSNRs, bit for bit.
import json, glob, os, sys
import sys; A='docs/results-testable-2026-12-17/run/cells'
B=sys.argv[1] if len(sys.argv) > 1 else 'docs/results-testable-2026-12-20-zen5/cells'
same=diff=0; worst=0.0; keys={}; wall_a=wall_b=0.0; n=0
for f in sorted(glob.glob(B+'/*-s0.json')):
    name=os.path.basename(f)
    if not os.path.exists(os.path.join(A,name)): print('no record', name); continue
    a=json.load(open(os.path.join(A,name))); b=json.load(open(f))
    n+=1
    for ra,rb in zip(a['rows'],b['rows']):
        for k in ('psnr_test','psnr_val','ssim_test'):
            if ra[k]==rb[k]: same+=1
            else:
                diff+=1; worst=max(worst,abs(ra[k]-rb[k])); keys[k]=max(keys.get(k,0),abs(ra[k]-rb[k]))
    wall_a+=a['rows'][-1]['wall_s']; wall_b+=b['rows'][-1]['wall_s']
print('differing keys (worst):', keys)
print(f'{n} cells compared: {same} values bit-identical, {diff} differ (worst {worst:.2e}); last-row wall_s sum Zen3 {wall_a:.0f} s, Zen5 {wall_b:.0f} s')
