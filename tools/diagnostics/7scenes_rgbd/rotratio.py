import os, sys; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gtcommon import *
gt=load_tum(D+'groundtruth.txt'); es=load_tum(sys.argv[1]); ks=[k for k in sorted(gt) if k in es]
for gap in [1,5,30,100,300]:
    E=[];G=[];tE=[];tG=[]
    for i in range(0,len(ks)-gap,max(1,gap//5)):
        a,b=ks[i],ks[i+gap]
        E.append(rv((np.linalg.inv(es[a])@es[b])[:3,:3])); G.append(rv((np.linalg.inv(gt[a])@gt[b])[:3,:3]))
        tE.append(np.linalg.norm((np.linalg.inv(es[a])@es[b])[:3,3])); tG.append(np.linalg.norm((np.linalg.inv(gt[a])@gt[b])[:3,3]))
    E=np.array(E);G=np.array(G)
    print(gap,'|angle| ratio %.3f'%(np.linalg.norm(E,axis=1).sum()/np.linalg.norm(G,axis=1).sum()),'axis slopes',' '.join('%.3f'%((E[:,k]@G[:,k])/(G[:,k]@G[:,k])) for k in range(3)),'trans ratio %.3f'%(sum(tE)/sum(tG)), 'rot err deg rms %.3f'%np.degrees(np.sqrt((np.linalg.norm(E-G,axis=1)**2).mean())))
