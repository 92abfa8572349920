# Register 7-Scenes depth into a colour camera: back-project with depth K (585), apply d->rgb extrinsic, project with K_rgb, z-buffer.
import sys, os, numpy as np, cv2
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
D=os.path.join(os.environ.get('SOL_SHARED', os.path.join(os.path.dirname(os.path.abspath(__file__)), '../../../../shared')), 'data/7scenes-redkitchen') + '/'
F=float(sys.argv[1]); ext=sys.argv[2] if len(sys.argv)>2 else 'liris'; tx=float(sys.argv[3]) if len(sys.argv)>3 else None
out=os.environ.get('TMPDIR', '/tmp') + f'/sol-ds-{F:g}-{ext}' + (f'-{tx:g}' if tx is not None else '') + (f'-fd{sys.argv[4]}' if len(sys.argv)>4 else '')
os.makedirs(out+'/depth',exist_ok=True)
for f in ['rgb','rgb.txt','depth.txt','associations.txt','groundtruth.txt']:
    if not os.path.exists(out+'/'+f): os.symlink(D+f,out+'/'+f)
open(out+'/camera.toml','w').write(f'fx = {F}\nfy = {F}\ncx = 320.0\ncy = 240.0\nwidth = 640\nheight = 480\ndepth_factor = 1000.0\n')
if ext=='liris':
    T=np.array([[9.9996518012567637e-01,2.6765126468950343e-03,-7.9041012313000904e-03,-2.5558943178152542e-02],
    [-2.7409311281316700e-03,9.9996302803027592e-01,-8.1504520778013286e-03,1.0109636268061706e-04],
    [7.8819942130445332e-03,8.1718328771890631e-03,9.9993554558014031e-01,2.0318321729487039e-03],[0,0,0,1]])
else:
    T=np.eye(4)
if tx is not None: T[0,3]=tx
fd=float(sys.argv[4]) if len(sys.argv)>4 else 585.0
H,W=480,640
u,v=np.meshgrid(np.arange(W),np.arange(H))
xn=(u-320)/fd; yn=(v-240)/fd
names=sorted(os.listdir(D+'depth'))
for n in names:
    d=cv2.imread(D+'depth/'+n,-1).astype(np.float64)/1000
    m=d>0
    P=np.stack([xn[m]*d[m],yn[m]*d[m],d[m]],0)
    Q=T[:3,:3]@P+T[:3,3:4]
    z=Q[2]; ok=z>0
    pu=np.round(F*Q[0][ok]/z[ok]+320).astype(int); pv=np.round(F*Q[1][ok]/z[ok]+240).astype(int); z=z[ok]
    ins=(pu>=0)&(pu<W)&(pv>=0)&(pv<H)
    pu,pv,z=pu[ins],pv[ins],z[ins]
    o=np.full(H*W,np.inf); idx=pv*W+pu
    np.minimum.at(o,idx,z)
    o[np.isinf(o)]=0
    cv2.imwrite(out+'/depth/'+n,np.round(o*1000).reshape(H,W).astype(np.uint16))
print(out)
