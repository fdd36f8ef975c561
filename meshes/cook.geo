// Cook's membrane (Cook 1974): a tapered panel clamped on the left (tag 1),
// sheared on the right (tag 3). Sizes are 1 here; load_mesh(..., spacing=h)
// meshes it uniformly at h instead. Edges: 1 left, 2 bottom, 3 right, 4 top.
Point(1) = {0, 0, 0, 1};
Point(2) = {48, 44, 0, 1};
Point(3) = {48, 60, 0, 1};
Point(4) = {0, 44, 0, 1};
Line(1) = {4, 1};
Line(2) = {1, 2};
Line(3) = {2, 3};
Line(4) = {3, 4};
Curve Loop(1) = {2, 3, 4, 1};
Plane Surface(1) = {1};
Physical Curve(1) = {1};
Physical Curve(2) = {2};
Physical Curve(3) = {3};
Physical Curve(4) = {4};
Physical Surface(1) = {1};
