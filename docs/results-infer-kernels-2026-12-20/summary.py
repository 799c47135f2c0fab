import csv, glob, os, statistics as st
import sys; O=sys.argv[1] if len(sys.argv)>1 else '/work/runs/infer'
rows={}
for d in sorted(glob.glob(O+'/r*-*-*/')):
    name=os.path.basename(d.rstrip('/')); r,sc,b=name.split('-')
    if not os.path.exists(d+'bench.csv'): continue
    for row in csv.DictReader(open(d+'bench.csv')):
        key=(sc,row['model'].split('-s0')[0][:22],row['scene'])
        rows.setdefault(key,{}).setdefault(b,[]).append((float(row['dense_path_ms']),float(row['auto_ms'])))
    for row in csv.DictReader(open(d+'kernels.csv')):
        if float(row['sparsity']) in (0.0,0.7,0.9):
            key=(sc,'layer %s s=%s'%(row['width'],row['sparsity']),'kernel')
            rows.setdefault(key,{}).setdefault(b,[]).append((float(row['dense_ms']),float(row['sparse_ms'])))
print('| scenario | model | scene | dense-path ms old | new | old/new | auto ms old | new | old/new |')
print('|---|---|---|---|---|---|---|---|---|')
for key in sorted(rows):
    v=rows[key]
    if 'old' not in v or 'new' not in v: continue
    o=[x[0] for x in v['old']]; n=[x[0] for x in v['new']]
    oa=[x[1] for x in v['old']]; na=[x[1] for x in v['new']]
    f=lambda xs: '/'.join('%.1f'%x for x in xs)
    print('| %s | %s | %s | %s | %s | %.2fx | %s | %s | %.2fx |'%(key[0],key[1],key[2],f(o),f(n),st.median(o)/st.median(n),f(oa),f(na),st.median(oa)/st.median(na)))
