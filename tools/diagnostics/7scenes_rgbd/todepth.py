import os
# est colour-camera trajectory -> depth-camera trajectory: T_wd = T_wc * T_cd (T_cd = d_to_rgb)
import sys, numpy as np
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import quatT
Text=np.array([[9.9996518012567637e-01,2.6765126468950343e-03,-7.9041012313000904e-03,-2.5558943178152542e-02],
    [-2.7409311281316700e-03,9.9996302803027592e-01,-8.1504520778013286e-03,1.0109636268061706e-04],
    [7.8819942130445332e-03,8.1718328771890631e-03,9.9993554558014031e-01,2.0318321729487039e-03],[0,0,0,1]])
if len(sys.argv)>3 and sys.argv[3]=='inv': Text=np.linalg.inv(Text)
def r2q(R):
    w=np.sqrt(max(0,1+R[0,0]+R[1,1]+R[2,2]))/2
    x=np.sqrt(max(0,1+R[0,0]-R[1,1]-R[2,2]))/2*np.sign(R[2,1]-R[1,2])
    y=np.sqrt(max(0,1-R[0,0]+R[1,1]-R[2,2]))/2*np.sign(R[0,2]-R[2,0])
    z=np.sqrt(max(0,1-R[0,0]-R[1,1]+R[2,2]))/2*np.sign(R[1,0]-R[0,1])
    q=np.array([x,y,z,w]); return q/np.linalg.norm(q)
with open(sys.argv[2],'w') as o:
    for l in open(sys.argv[1]):
        if l.startswith('#') or not l.strip(): continue
        v=l.split(); M=quatT(list(map(float,v[1:])))@Text
        q=r2q(M[:3,:3]); o.write(v[0]+' '+' '.join('%.9f'%x for x in list(M[:3,3])+list(q))+'\n')
