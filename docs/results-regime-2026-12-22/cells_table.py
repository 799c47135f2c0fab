import json,glob,os,sys
d=sys.argv[1]
order=['dense','A1','A2','A3','A4','CFP','S']
names={'dense':'dense control','A1':'A1 coarse one-shot','A2':'A2 fine one-shot','A3':'A3 coarse iterative','A4':'A4 fine iterative','CFP':'CFP','S':'S structured'}
cells=[json.load(open(f)) for f in glob.glob(os.path.join(d,'*.json'))]
def key(c):
    s=c['spec'];return (order.index(s['table']) if s['table'] in order else 99, s['coarse'], s['fine'], s['seed'])
print('| cell | test dB at paper steps (0, 5k, 10k, ...; + past the paper\'s end) | status | seconds |')
print('|---|---|---|---|')
for c in sorted(cells,key=key):
    s=c['spec']; rows=sorted(c['rows'],key=lambda r:r['step'])
    end=30000 if s['method']=='iterative' else 20000
    parts=[]
    for r in rows:
        v='%.2f'%r['psnr_test']
        if r['paper_step']>end: v='+'+v
        parts.append(v)
    # only first '+' marked
    out=[];seen=False
    for p in parts:
        if p.startswith('+'):
            out.append(p if not seen else p[1:]); seen=True
        else: out.append(p)
    t=s['table']
    if t=='dense': label=names[t]
    elif t in('CFP','S'): label='%s %d/%d%%'%(names[t],round(s['coarse']*100),round(s['fine']*100))
    else:
        sp=s['coarse'] if s['network']=='coarse' else s['fine']
        label='%s %d%%'%(names[t],round(sp*100))
    if s['seed']: label+=', seed %d'%s['seed']
    if rows[-1]['paper_step']>=2*end: out[-1]+=' (cap)'
    wall=max(r['wall_s'] for r in rows)
    st=c['status']+(' '+c['message'] if c['message'] else '')
    print('| %s | %s | %s | %s |'%(label,', '.join(out),st,'{:,}'.format(round(wall))))
