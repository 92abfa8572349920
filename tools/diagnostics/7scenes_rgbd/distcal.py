import os
# GT-free: does colour radial distortion (k1,k2) improve PnP consistency? + GT slope diag.
import sys, numpy as np, cv2
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
assoc=[l.split() for l in open(D+'associations.txt') if not l.startswith('#')]
gt=load_tum(D+'groundtruth.txt')
Text=np.array([[9.9996518012567637e-01,2.6765126468950343e-03,-7.9041012313000904e-03,-2.5558943178152542e-02],
    [-2.7409311281316700e-03,9.9996302803027592e-01,-8.1504520778013286e-03,1.0109636268061706e-04],
    [7.8819942130445332e-03,8.1718328771890631e-03,9.9993554558014031e-01,2.0318321729487039e-03],[0,0,0,1]])
F=float(sys.argv[1]); gap=int(sys.argv[2]); step=int(sys.argv[3]); KS=[tuple(map(float,x.split(':'))) for x in sys.argv[4].split(',')]
H,W=480,640; fd=585.0
u,v=np.meshgrid(np.arange(W),np.arange(H)); xn=((u-320)/fd).ravel(); yn=((v-240)/fd).ravel()
K=np.array([[F,0,320],[0,F,240],[0,0,1.]])
def register(d,k1,k2):
    m=d.ravel()>0; z0=d.ravel()[m]
    P=np.stack([xn[m]*z0,yn[m]*z0,z0],0); Q=Text[:3,:3]@P+Text[:3,3:4]; z=Q[2]
    x=Q[0]/z; y=Q[1]/z; r2=x*x+y*y; c=1+k1*r2+k2*r2*r2
    pu=np.round(F*x*c+320).astype(int); pv=np.round(F*y*c+240).astype(int)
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
    pairs.append((pa,pb,cv2.imread(D+a[3],-1).astype(np.float64)/1000,np.linalg.inv(np.linalg.inv(gt[a[0]])@gt[b[0]])))
for k1,k2 in KS:
    dist=np.array([k1,k2,0,0.])
    res=[];E=[];G=[]
    for pa,pb,dep,Tg in pairs:
        r=register(dep,k1,k2); z=r[np.round(pa[:,1]).astype(int),np.round(pa[:,0]).astype(int)]; ok=z>0
        na=cv2.undistortPoints(pa[ok].reshape(-1,1,2),K,dist).reshape(-1,2); nb=cv2.undistortPoints(pb[ok].reshape(-1,1,2),K,dist).reshape(-1,2)
        X=np.stack([na[:,0]*z[ok],na[:,1]*z[ok],z[ok]],1); qb=nb*F+np.array([320,240])
        s,rvec,tvec,inl=cv2.solvePnPRansac(X,qb,K,None,reprojectionError=3.0,iterationsCount=300,confidence=0.999,flags=cv2.SOLVEPNP_EPNP)
        if not s: continue
        rvec,tvec=cv2.solvePnPRefineLM(X[inl.ravel()],qb[inl.ravel()],K,None,rvec,tvec)
        pr=cv2.projectPoints(X,rvec,tvec,K,None)[0].reshape(-1,2); e=np.linalg.norm(pr-qb,axis=1)
        res.append(np.minimum(e,3.0)**2); E.append(rvec.ravel()); G.append(rv(Tg[:3,:3]))
    res=np.concatenate(res); E=np.array(E); G=np.array(G)
    print(f'k1 {k1:+.3f} k2 {k2:+.3f}: trunc-mse {res.mean():.4f} frac<3 {np.mean(res<9):.4f} | diag GT slopes', ' '.join('%.3f'%((E[:,k]@G[:,k])/(G[:,k]@G[:,k])) for k in range(3)),flush=True)
