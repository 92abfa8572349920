import os
import numpy as np, cv2
D=os.path.join(os.environ.get('SOL_SHARED', os.path.join(os.path.dirname(os.path.abspath(__file__)), '../../../../shared')), 'data/7scenes-redkitchen') + '/'
def quatT(v):
    t=np.array(v[:3]); x,y,z,w=v[3:]
    R=np.array([[1-2*(y*y+z*z),2*(x*y-z*w),2*(x*z+y*w)],[2*(x*y+z*w),1-2*(x*x+z*z),2*(y*z-x*w)],[2*(x*z-y*w),2*(y*z+x*w),1-2*(x*x+y*y)]])
    M=np.eye(4); M[:3,:3]=R; M[:3,3]=t; return M
def load_tum(p):
    out={}
    for l in open(p):
        if l.startswith('#') or not l.strip(): continue
        v=list(map(float,l.split())); out['%.6f'%v[0]]=quatT(v[1:])
    return out
def rv(R): return cv2.Rodrigues(np.ascontiguousarray(R))[0].ravel()
