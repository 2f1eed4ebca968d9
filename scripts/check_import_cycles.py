#!/usr/bin/env python3
# File-level import cycles among src/**/*.rs (use crate::/super::/self:: paths, one level of
# braces expanded; mod.rs/lib.rs re-export hubs ignored). Exit 1 when a cycle exists.
import os,re,sys
root=sys.argv[1] if len(sys.argv)>1 else 'src'
files={}
for dp,dn,fn in os.walk(root):
    for f in fn:
        if f.endswith('.rs'):
            p=os.path.join(dp,f)
            files[p]=open(p).read()
def modpath(p):
    r=p[len(root)+1:-3]
    parts=r.split('/')
    if parts[-1] in ('mod','lib','main'): parts=parts[:-1]
    return parts
mp={tuple(modpath(p)):p for p in files}
def resolve(parts):
    # longest prefix that is a module file
    for k in range(len(parts),0,-1):
        if tuple(parts[:k]) in mp: return mp[tuple(parts[:k])]
    return None
edges={p:set() for p in files}
for p,s in files.items():
    # strip test modules
    s=re.split(r'#\[cfg\(test\)\]\s*mod tests',s)[0]
    me=modpath(p)
    isdir = os.path.basename(p) in ('mod.rs','lib.rs')
    # expand one level of braces: X::{a, b::c} -> X::a, X::b::c
    def expand(mm):
        pre=mm.group(1); items=[i.strip() for i in mm.group(2).split(',') if i.strip()]
        return ' '.join(pre+'::'+i.split(' as ')[0] for i in items)+';'
    for _ in range(2):
        s=re.sub(r'\b((?:crate|super|self)(?:::[A-Za-z_][A-Za-z0-9_]*)*)::\{([^{}]*)\}',expand,s)
    for m in re.finditer(r'\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)',s):
        head,rest=m.group(1),[x for x in m.group(2).split('::') if x]
        if head=='crate': base=[]
        elif head=='self': base=list(me) if isdir else list(me[:-1])+[me[-1]]
        else:
            base=list(me[:-1]) if isdir else list(me[:-1])
            if not isdir: pass
        if head=='super':
            base = list(me[:-1]) if not isdir else list(me[:-1])
            if isdir: base=list(me[:-1])
            else: base=list(me[:-1])
        # for non-dir file, super = parent module (me[:-1]); for mod.rs, super = me[:-1]
        tgt=resolve(base+rest)
        if tgt and tgt!=p: edges[p].add(tgt)
# ignore edges to lib.rs/mod.rs that are parents (re-export hubs)? report cycles excluding mod.rs hubs
def hub(p): return os.path.basename(p) in ('mod.rs','lib.rs')
sys.setrecursionlimit(10000)
idx={};low={};st=[];on=set();res=[];c=[0]
def sc(v):
    idx[v]=low[v]=c[0];c[0]+=1;st.append(v);on.add(v)
    for w in edges[v]:
        if hub(w) or hub(v): continue
        if w not in idx: sc(w);low[v]=min(low[v],low[w])
        elif w in on: low[v]=min(low[v],idx[w])
    if low[v]==idx[v]:
        comp=[]
        while True:
            w=st.pop();on.discard(w);comp.append(w)
            if w==v:break
        if len(comp)>1: res.append(comp)
for v in files:
    if v not in idx: sc(v)
for r in res: print('CYCLE:',sorted(r))
print('cycles',len(res))
sys.exit(1 if res else 0)
