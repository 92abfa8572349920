import os, sys; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
gt=load_tum(D+'groundtruth.txt'); es=load_tum(sys.argv[1]); ks=[k for k in sorted(gt) if k in es]
g0=gt[ks[0]]; e0=es[ks[0]]
for i in range(0,len(ks),50):
    G=np.linalg.inv(g0)@gt[ks[i]]; E=np.linalg.inv(e0)@es[ks[i]]
    print(i,'gt rot',np.round(np.degrees(rv(G[:3,:3])),2),'est rot',np.round(np.degrees(rv(E[:3,:3])),2),'gt t',np.round(G[:3,3],3),'est t',np.round(E[:3,3],3))
