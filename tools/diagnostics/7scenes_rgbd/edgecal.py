import os
# GT-free: alignment of registered-depth discontinuities with colour edges, as a function of colour focal F.
import sys, numpy as np, cv2
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
assoc=[l.split() for l in open(D+'associations.txt') if not l.startswith('#')]
Text=np.array([[9.9996518012567637e-01,2.6765126468950343e-03,-7.9041012313000904e-03,-2.5558943178152542e-02],
    [-2.7409311281316700e-03,9.9996302803027592e-01,-8.1504520778013286e-03,1.0109636268061706e-04],
    [7.8819942130445332e-03,8.1718328771890631e-03,9.9993554558014031e-01,2.0318321729487039e-03],[0,0,0,1]])
Fs=[float(x) for x in sys.argv[1].split(',')]; step=int(sys.argv[2]); txs=[float(x) for x in sys.argv[3].split(',')] if len(sys.argv)>3 else [Text[0,3]]
H,W=480,640; fd=585.0
u,v=np.meshgrid(np.arange(W),np.arange(H)); xn=((u-320)/fd).ravel(); yn=((v-240)/fd).ravel()
def register(d,F,T):
    m=d.ravel()>0; z0=d.ravel()[m]
    P=np.stack([xn[m]*z0,yn[m]*z0,z0],0); Q=T[:3,:3]@P+T[:3,3:4]; z=Q[2]
    pu=np.round(F*Q[0]/z+320).astype(int); pv=np.round(F*Q[1]/z+240).astype(int)
    ins=(pu>=0)&(pu<W)&(pv>=0)&(pv<H)&(z>0)
    o=np.full(H*W,np.inf); np.minimum.at(o,pv[ins]*W+pu[ins],z[ins]); o[np.isinf(o)]=0; return o.reshape(H,W)
frames=[]
for i in range(0,len(assoc),step):
    a=assoc[i]; g=cv2.imread(D+a[1],0).astype(np.float32)
    gm=np.hypot(cv2.Sobel(g,cv2.CV_32F,1,0,ksize=3),cv2.Sobel(g,cv2.CV_32F,0,1,ksize=3))
    gm=cv2.GaussianBlur(gm,(5,5),1.0)
    frames.append((cv2.imread(D+a[3],-1).astype(np.float64)/1000,gm))
for tx in txs:
  T=Text.copy(); T[0,3]=tx
  for F in Fs:
    sc=[]
    for d,gm in frames:
        r=register(d,F,T).astype(np.float32)
        r=cv2.morphologyEx(r,cv2.MORPH_CLOSE,np.ones((3,3),np.uint8))  # fill 1-px holes
        valid=r>0
        # depth discontinuities: relative jump > 10% between neighbours, both valid
        dx=np.zeros_like(r,bool); dy=np.zeros_like(r,bool)
        a_,b_=r[:,1:],r[:,:-1]; dx[:,1:]=(a_>0)&(b_>0)&(np.abs(a_-b_)>0.1*np.minimum(a_,b_))
        a_,b_=r[1:,:],r[:-1,:]; dy[1:,:]=(a_>0)&(b_>0)&(np.abs(a_-b_)>0.1*np.minimum(a_,b_))
        e=dx|dy
        e[:20,:]=False;e[-20:,:]=False;e[:,:20]=False;e[:,-20:]=False
        if e.sum()<50: continue
        sc.append(gm[e].mean()/gm[valid].mean())
    print(f'tx {tx:+.4f} F {F:.0f}: edge score {np.mean(sc):.4f} (n={len(sc)})',flush=True)
