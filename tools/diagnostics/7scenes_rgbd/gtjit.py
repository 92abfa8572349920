import os, sys; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
gt=load_tum(D+'groundtruth.txt'); ks=sorted(gt)
P=[gt[k] for k in ks]
for gap in [1,2,5,10,20]:
    w=np.array([rv((np.linalg.inv(P[i])@P[i+gap])[:3,:3]) for i in range(len(P)-gap)])
    print(gap, 'mean |w| deg', np.degrees(np.linalg.norm(w,axis=1).mean()), 'per-axis rms deg', np.degrees(np.sqrt((w**2).mean(0))))
# second difference of rotation per frame as jitter measure
w1=np.array([rv((np.linalg.inv(P[i])@P[i+1])[:3,:3]) for i in range(len(P)-1)])
print('accel rms deg', np.degrees(np.sqrt(((w1[1:]-w1[:-1])**2).mean(0))))
