import os
# GT-free focal self-calibration: for candidate colour focal F, register depth (K_d=585, LIRIS extrinsic) into colour,
# lift ORB keypoints of frame i to 3D, PnP into frame i+gap; score = reprojection residuals of inliers (GT-free).
# GT rotation ratio printed only as a diagnosis.
import sys, numpy as np, cv2
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
assoc=[l.split() for l in open(D+'associations.txt') if not l.startswith('#')]
gt=load_tum(D+'groundtruth.txt')
Text=np.array([[9.9996518012567637e-01,2.6765126468950343e-03,-7.9041012313000904e-03,-2.5558943178152542e-02],
    [-2.7409311281316700e-03,9.9996302803027592e-01,-8.1504520778013286e-03,1.0109636268061706e-04],
    [7.8819942130445332e-03,8.1718328771890631e-03,9.9993554558014031e-01,2.0318321729487039e-03],[0,0,0,1]])
mode=sys.argv[1] if len(sys.argv)>1 else 'liris'
if mode=='id': Text=np.eye(4)
Fs=[float(x) for x in sys.argv[2].split(',')] if len(sys.argv)>2 else [480,500,510,520,525,530,540,560,585]
gap=int(sys.argv[3]) if len(sys.argv)>3 else 5
step=int(sys.argv[4]) if len(sys.argv)>4 else 10
H,W=480,640; fd=585.0
u,v=np.meshgrid(np.arange(W),np.arange(H)); xn=((u-320)/fd).ravel(); yn=((v-240)/fd).ravel()
def register(d,F):
    m=d.ravel()>0; z0=d.ravel()[m]
    P=np.stack([xn[m]*z0,yn[m]*z0,z0],0); Q=Text[:3,:3]@P+Text[:3,3:4]; z=Q[2]
    pu=np.round(F*Q[0]/z+320).astype(int); pv=np.round(F*Q[1]/z+240).astype(int)
    ins=(pu>=0)&(pu<W)&(pv>=0)&(pv<H)&(z>0)
    o=np.full(H*W,np.inf); np.minimum.at(o,pv[ins]*W+pu[ins],z[ins]); o[np.isinf(o)]=0; return o.reshape(H,W)
orb=cv2.ORB_create(1500); bf=cv2.BFMatcher(cv2.NORM_HAMMING,crossCheck=True)
pairs=[]
for i in range(0,len(assoc)-gap,step):
    a,b=assoc[i],assoc[i+gap]
    ga=cv2.imread(D+a[1],0); gb=cv2.imread(D+b[1],0)
    ka,da=orb.detectAndCompute(ga,None); kb,db=orb.detectAndCompute(gb,None)
    ms=bf.match(da,db)
    pa=np.array([ka[m.queryIdx].pt for m in ms]); pb=np.array([kb[m.trainIdx].pt for m in ms])
    dep=cv2.imread(D+a[3],-1).astype(np.float64)/1000
    Tg=np.linalg.inv(np.linalg.inv(gt[a[0]])@gt[b[0]])
    pairs.append((pa,pb,dep,Tg))
print('pairs',len(pairs))
for F in Fs:
    K=np.array([[F,0,320],[0,F,240],[0,0,1.]])
    res=[];ninl=0;ntot=0;E=[];G=[]
    for pa,pb,dep,Tg in pairs:
        r=register(dep,F)
        iu=np.round(pa[:,0]).astype(int); iv=np.round(pa[:,1]).astype(int)
        z=r[iv,iu]; ok=z>0
        if ok.sum()<20: continue
        X=np.stack([(pa[ok,0]-320)/F*z[ok],(pa[ok,1]-240)/F*z[ok],z[ok]],1)
        succ,rvec,tvec,inl=cv2.solvePnPRansac(X,pb[ok],K,None,reprojectionError=3.0,iterationsCount=300,confidence=0.999,flags=cv2.SOLVEPNP_EPNP)
        if not succ or inl is None: continue
        inl=inl.ravel()
        rvec,tvec=cv2.solvePnPRefineLM(X[inl],pb[ok][inl],K,None,rvec,tvec)
        # score: all matches with depth, robust residual (truncated at 3px) -> GT-free
        proj=cv2.projectPoints(X,rvec,tvec,K,None)[0].reshape(-1,2)
        e=np.linalg.norm(proj-pb[ok],axis=1)
        res.append(np.minimum(e,3.0)**2); ninl+=(e<3).sum(); ntot+=len(e)
        E.append(rvec.ravel()); G.append(rv(Tg[:3,:3]))
    res=np.concatenate(res); E=np.array(E); G=np.array(G)
    sl=[(E[:,k]@G[:,k])/(G[:,k]@G[:,k]) for k in range(3)]
    print(f'F {F:6.1f} trunc-mse {res.mean():.4f} inlier-frac {ninl/ntot:.4f} inl-rms {np.sqrt(res[res<9].mean()):.4f}  | diag GT rot slope x {sl[0]:.3f} y {sl[1]:.3f} z {sl[2]:.3f}',flush=True)
