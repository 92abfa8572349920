import os
# DIAGNOSIS ONLY (uses GT): scale GT relative rotations (rotation vector x s, translation kept) and see which s makes
# (a) colour ORB matches (F, registered depth) and (b) depth-to-depth warps (f_d=585) most consistent.
import sys, numpy as np, cv2
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
assoc=[l.split() for l in open(D+'associations.txt') if not l.startswith('#')]
gt=load_tum(D+'groundtruth.txt')
Text=np.array([[9.9996518012567637e-01,2.6765126468950343e-03,-7.9041012313000904e-03,-2.5558943178152542e-02],
    [-2.7409311281316700e-03,9.9996302803027592e-01,-8.1504520778013286e-03,1.0109636268061706e-04],
    [7.8819942130445332e-03,8.1718328771890631e-03,9.9993554558014031e-01,2.0318321729487039e-03],[0,0,0,1]])
F=float(sys.argv[1]); gap=int(sys.argv[2]); step=int(sys.argv[3]); S=[1.0]; est=None; shift=float(sys.argv[4])
H,W=480,640; fd=585.0
u,v=np.meshgrid(np.arange(W),np.arange(H)); xn=((u-320)/fd).ravel(); yn=((v-240)/fd).ravel()
def register(d):
    m=d.ravel()>0; z0=d.ravel()[m]
    P=np.stack([xn[m]*z0,yn[m]*z0,z0],0); Q=Text[:3,:3]@P+Text[:3,3:4]; z=Q[2]
    pu=np.round(F*Q[0]/z+320).astype(int); pv=np.round(F*Q[1]/z+240).astype(int)
    ins=(pu>=0)&(pu<W)&(pv>=0)&(pv<H)&(z>0)
    o=np.full(H*W,np.inf); np.minimum.at(o,pv[ins]*W+pu[ins],z[ins]); o[np.isinf(o)]=0; return o.reshape(H,W)
def scaled(T,s):
    R=cv2.Rodrigues(rv(T[:3,:3])*s)[0]; M=np.eye(4); M[:3,:3]=R; M[:3,3]=T[:3,3]; return M
ks=sorted(gt)
def gti(x):
    j=int(np.floor(x)); f=x-j; j=min(max(j,0),len(ks)-2); A=gt[ks[j]]; B=gt[ks[j+1]]
    dT=np.linalg.inv(A)@B; M=np.eye(4); M[:3,:3]=cv2.Rodrigues(rv(dT[:3,:3])*f)[0]; M[:3,3]=dT[:3,3]*f; return A@M
orb=cv2.ORB_create(1500); bf=cv2.BFMatcher(cv2.NORM_HAMMING,crossCheck=True)
pairs=[]
for i in range(0,len(assoc)-gap,step):
    a,b=assoc[i],assoc[i+gap]
    ga=cv2.imread(D+a[1],0); gb=cv2.imread(D+b[1],0)
    ka,da=orb.detectAndCompute(ga,None); kb,db=orb.detectAndCompute(gb,None)
    ms=bf.match(da,db)
    pa=np.array([ka[m.queryIdx].pt for m in ms]); pb=np.array([kb[m.trainIdx].pt for m in ms])
    dA=cv2.imread(D+a[3],-1).astype(np.float64)/1000; dB=cv2.imread(D+b[3],-1).astype(np.float64)/1000
    r=register(dA); z=r[np.round(pa[:,1]).astype(int),np.round(pa[:,0]).astype(int)]; ok=z>0
    X=np.stack([(pa[ok,0]-320)/F*z[ok],(pa[ok,1]-240)/F*z[ok],z[ok]],1)
    Tdd=np.linalg.inv(gti(i+gap+shift))@gti(i+shift)
    if est is not None: Tdd=np.linalg.inv(Text)@(np.linalg.inv(est[b[0]])@est[a[0]])@Text
    pairs.append((X,pb[ok],dA,dB,Tdd))
K=np.array([[F,0,320],[0,F,240],[0,0,1.]])
for s in S:
    ec=[];ed=[]
    for X,pb,dA,dB,Tdd in pairs:
        Td=scaled(Tdd,s); Tcc=Text@Td@np.linalg.inv(Text)
        Y=(Tcc[:3,:3]@X.T+Tcc[:3,3:4]).T; p=(K@Y.T).T; p=p[:,:2]/p[:,2:3]; ec.append(np.linalg.norm(p-pb,axis=1))
        m=dA.ravel()>0; z0=dA.ravel()[m][::7]; P=np.stack([xn[m][::7]*z0,yn[m][::7]*z0,z0],0)
        Q=Td[:3,:3]@P+Td[:3,3:4]; pu=np.round(fd*Q[0]/Q[2]+320).astype(int); pv=np.round(fd*Q[1]/Q[2]+240).astype(int)
        ins=(pu>=0)&(pu<W)&(pv>=0)&(pv<H)&(Q[2]>0)
        zt=dB[pv[ins],pu[ins]]; zz=Q[2][ins]; okd=zt>0
        ed.append(np.abs(zt[okd]-zz[okd]))
    ec=np.concatenate(ec); ed=np.concatenate(ed)
    print(f's {s:.3f}: colour median {np.median(ec):.3f}px frac<2px {np.mean(ec<2):.3f} | depth warp median |dz| {1000*np.median(ed):.2f}mm frac<1cm {np.mean(ed<0.01):.3f}',flush=True)
