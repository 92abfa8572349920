import os
import sys, numpy as np, cv2
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
assoc=[l.split() for l in open(D+'associations.txt') if not l.startswith('#')]
gt=load_tum(D+'groundtruth.txt'); es=load_tum(sys.argv[1]); F=float(sys.argv[2]); gap=int(sys.argv[3]); step=int(sys.argv[4]); dsdir=sys.argv[5]
K=np.array([[F,0,320],[0,F,240],[0,0,1.]])
orb=cv2.ORB_create(2000); bf=cv2.BFMatcher(cv2.NORM_HAMMING,crossCheck=True)
P=[];S=[];G=[]
for i in range(0,len(assoc)-gap,step):
    a,b=assoc[i],assoc[i+gap]
    ga=cv2.imread(D+a[1],0); gb=cv2.imread(D+b[1],0)
    ka,da=orb.detectAndCompute(ga,None); kb,db=orb.detectAndCompute(gb,None)
    ms=bf.match(da,db)
    pa=np.array([ka[m.queryIdx].pt for m in ms]); pb=np.array([kb[m.trainIdx].pt for m in ms])
    r=cv2.imread(dsdir+'/'+a[3],-1).astype(np.float64)/1000
    z=r[np.round(pa[:,1]).astype(int),np.round(pa[:,0]).astype(int)]; ok=z>0
    X=np.stack([(pa[ok,0]-320)/F*z[ok],(pa[ok,1]-240)/F*z[ok],z[ok]],1)
    s,rvec,tvec,inl=cv2.solvePnPRansac(X,pb[ok],K,None,reprojectionError=2.0,iterationsCount=500,confidence=0.999,flags=cv2.SOLVEPNP_EPNP)
    if not s or len(inl)<50: continue
    rvec,tvec=cv2.solvePnPRefineLM(X[inl.ravel()],pb[ok][inl.ravel()],K,None,rvec,tvec)
    P.append(rvec.ravel()); S.append(rv((np.linalg.inv(es[b[0]])@es[a[0]])[:3,:3])); G.append(rv((np.linalg.inv(gt[b[0]])@gt[a[0]])[:3,:3]))
P,S,G=map(np.array,(P,S,G))
def sl(E,R): return ' '.join('%.3f'%((E[:,k]@R[:,k])/(R[:,k]@R[:,k])) for k in range(3))
print('pairs',len(P),'gap',gap)
print('PnP vs GT slopes', sl(P,G), ' rms diff deg', np.round(np.degrees(np.sqrt(((P-G)**2).mean(0))),3))
print('SLAM vs GT slopes', sl(S,G), ' rms diff deg', np.round(np.degrees(np.sqrt(((S-G)**2).mean(0))),3))
print('SLAM vs PnP slopes', sl(S,P), ' rms diff deg', np.round(np.degrees(np.sqrt(((S-P)**2).mean(0))),3))
