import os
# DIAGNOSIS ONLY (uses GT): which colour focal F makes GT relative poses consistent with colour ORB matches?
import sys, numpy as np, cv2
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
exec(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), 'selfcal.py')).read().split("orb=cv2")[0].split("assoc=")[0])
assoc=[l.split() for l in open(D+'associations.txt') if not l.startswith('#')]
gt=load_tum(D+'groundtruth.txt')
Text=np.array([[9.9996518012567637e-01,2.6765126468950343e-03,-7.9041012313000904e-03,-2.5558943178152542e-02],
    [-2.7409311281316700e-03,9.9996302803027592e-01,-8.1504520778013286e-03,1.0109636268061706e-04],
    [7.8819942130445332e-03,8.1718328771890631e-03,9.9993554558014031e-01,2.0318321729487039e-03],[0,0,0,1]])
Fs=[float(x) for x in sys.argv[1].split(',')]; gap=int(sys.argv[2]); step=int(sys.argv[3]); fdep=float(sys.argv[4]) if len(sys.argv)>4 else 585.0
H,W=480,640
u,v=np.meshgrid(np.arange(W),np.arange(H)); xn=((u-320)/fdep).ravel(); yn=((v-240)/fdep).ravel()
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
    Tdd=np.linalg.inv(gt[b[0]])@gt[a[0]]   # depth_a coords -> depth_b coords
    Tcc=Text@Tdd@np.linalg.inv(Text)
    pairs.append((pa,pb,dep,Tcc))
for F in Fs:
    K=np.array([[F,0,320],[0,F,240],[0,0,1.]]); allr=[]
    for pa,pb,dep,Tcc in pairs:
        r=register(dep,F); iu=np.round(pa[:,0]).astype(int); iv=np.round(pa[:,1]).astype(int); z=r[iv,iu]; ok=z>0
        X=np.stack([(pa[ok,0]-320)/F*z[ok],(pa[ok,1]-240)/F*z[ok],z[ok]],1)
        Y=(Tcc[:3,:3]@X.T+Tcc[:3,3:4]).T
        p=(K@Y.T).T; p=p[:,:2]/p[:,2:3]; e=np.linalg.norm(p-pb[ok],axis=1); allr.append(e)
    e=np.concatenate(allr)
    print(f'F {F:.0f} fdep {fdep:.0f} gap {gap}: median err {np.median(e):.3f} px, trunc10-mse {np.mean(np.minimum(e,10)**2):.3f}, frac<3px {np.mean(e<3):.3f}',flush=True)
print('--- PnP vs GT rotation (colour frame), F=%s'%Fs[-1])
F=Fs[-1]; K=np.array([[F,0,320],[0,F,240],[0,0,1.]]); E=[];G=[]
for pa,pb,dep,Tcc in pairs:
    r=register(dep,F); iu=np.round(pa[:,0]).astype(int); iv=np.round(pa[:,1]).astype(int); z=r[iv,iu]; ok=z>0
    X=np.stack([(pa[ok,0]-320)/F*z[ok],(pa[ok,1]-240)/F*z[ok],z[ok]],1)
    s,rvec,tvec,inl=cv2.solvePnPRansac(X,pb[ok],K,None,reprojectionError=3.0,iterationsCount=300,confidence=0.999,flags=cv2.SOLVEPNP_EPNP)
    if not s: continue
    rvec,tvec=cv2.solvePnPRefineLM(X[inl.ravel()],pb[ok][inl.ravel()],K,None,rvec,tvec)
    E.append(rvec.ravel()); G.append(rv(Tcc[:3,:3]))
E=np.array(E);G=np.array(G); big=np.linalg.norm(G,axis=1)>np.radians(3)
print('pairs',len(E),'big',big.sum(),'|angle| ratio big', np.linalg.norm(E[big],axis=1).sum()/np.linalg.norm(G[big],axis=1).sum())
print('slopes e~g', [(E[:,k]@G[:,k])/(G[:,k]@G[:,k]) for k in range(3)], 'slopes g~e (reverse)', [(E[:,k]@E[:,k])/(G[:,k]@E[:,k]) for k in range(3)])
print('rms diff deg per axis', np.degrees(np.sqrt(((E-G)**2).mean(0))), 'gt rms deg', np.degrees(np.sqrt((G**2).mean(0))))
