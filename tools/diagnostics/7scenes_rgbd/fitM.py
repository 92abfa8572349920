import os, sys; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
gt=load_tum(D+'groundtruth.txt'); es=load_tum(sys.argv[1]); ks=[k for k in sorted(gt) if k in es]
gap=int(sys.argv[2])
E=[];G=[]
for i in range(0,len(ks)-gap,3):
    a,b=ks[i],ks[i+gap]
    E.append(rv((np.linalg.inv(es[a])@es[b])[:3,:3])); G.append(rv((np.linalg.inv(gt[a])@gt[b])[:3,:3]))
E=np.array(E);G=np.array(G)
M,res,_,_=np.linalg.lstsq(E,G,rcond=None); M=M.T  # G ~ M E
print('M (gt = M est):\n',np.round(M,3))
U,S,Vt=np.linalg.svd(M); print('singular values',np.round(S,3)); R=U@Vt; print('polar rotation angle deg',np.degrees(np.linalg.norm(rv(R))), 'axis',np.round(rv(R)/max(1e-9,np.linalg.norm(rv(R))),3))
Ssym=Vt.T@np.diag(S)@Vt; print('symmetric stretch:\n',np.round(Ssym,3))
print('resid rms deg', np.degrees(np.sqrt(((G-E@M.T)**2).mean(0))), 'vs identity', np.degrees(np.sqrt(((G-E)**2).mean(0))))
