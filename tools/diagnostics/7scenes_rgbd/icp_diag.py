import os
import cv2, numpy as np, sys
D=os.path.join(os.environ.get('SOL_SHARED', os.path.join(os.path.dirname(os.path.abspath(__file__)), '../../../../shared')), 'data/7scenes-redkitchen') + '/'
assoc=[l.split() for l in open(D+'associations.txt') if not l.startswith('#')]
gt={}
for l in open(D+'groundtruth.txt'):
    if l.startswith('#'): continue
    v=list(map(float,l.split())); gt['%.6f'%v[0]]=v[1:]
def T(v):
    t=np.array(v[:3]); x,y,z,w=v[3:]
    R=np.array([[1-2*(y*y+z*z),2*(x*y-z*w),2*(x*z+y*w)],[2*(x*y+z*w),1-2*(x*x+z*z),2*(y*z-x*w)],[2*(x*z-y*w),2*(y*z+x*w),1-2*(x*x+y*y)]])
    M=np.eye(4); M[:3,:3]=R; M[:3,3]=t; return M
f=float(sys.argv[1]) if len(sys.argv)>1 else 585.0
gap=int(sys.argv[2]) if len(sys.argv)>2 else 5
K=np.array([[f,0,320],[0,f,240],[0,0,1]],np.float32)
s=cv2.OdometrySettings(); s.setCameraMatrix(K)
od=cv2.Odometry(cv2.OdometryType_DEPTH,s,cv2.OdometryAlgoType_COMMON)
def rv(R): return cv2.Rodrigues(R)[0].ravel()
E=[];G=[];TE=[];TG=[]
for i in range(0,len(assoc)-gap,gap):
    a=assoc[i]; b=assoc[i+gap]
    da=cv2.imread(D+a[3],-1).astype(np.float32)/1000; db=cv2.imread(D+b[3],-1).astype(np.float32)/1000
    da[da==0]=np.nan; db[db==0]=np.nan
    fa=cv2.OdometryFrame(depth=da); fb=cv2.OdometryFrame(depth=db)
    od.prepareFrames(fa,fb)
    ok,Rt=od.compute(fa,fb)
    if not ok: continue
    Tg=np.linalg.inv(T(gt[a[0]]))@T(gt[b[0]])  # pose of b in a = maps b-coords to a-coords
    Tg=np.linalg.inv(Tg) # maps a coords -> b coords
    E.append(rv(Rt[:3,:3])); G.append(rv(Tg[:3,:3])); TE.append(Rt[:3,3]); TG.append(Tg[:3,3])
E=np.array(E);G=np.array(G);TE=np.array(TE);TG=np.array(TG)
print('f',f,'gap',gap,'pairs',len(E))
print('angle ratio sum|e|/sum|g|', np.linalg.norm(E,axis=1).sum()/np.linalg.norm(G,axis=1).sum())
for ax in range(3):
    g=G[:,ax]; e=E[:,ax]; print(' axis',ax,'LS slope e~g', (e@g)/(g@g), 'rms resid', np.sqrt(np.mean((e-(e@g)/(g@g)*g)**2)))
print('trans ratio', np.linalg.norm(TE,axis=1).sum()/np.linalg.norm(TG,axis=1).sum())
print('rot err deg median', np.degrees(np.median(np.linalg.norm(E-G,axis=1))))
