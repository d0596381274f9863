// Reference outputs of PCL's GeometricConsistencyGrouping and Hough3DGrouping on fixed
// correspondence sets (see make_inputs.py for the input format). Built once against
// Debian's libpcl-dev to produce the committed test fixtures; not part of taskpose.
//
// Output (one file per case):
//   gc <n_clusters>, then per cluster: "cluster <k> <n>" + n lines "model scene" + 4 lines of the 4x4
//   hg <n_clusters>, the same layout
#include <pcl/point_types.h>
#include <pcl/point_cloud.h>
#include <pcl/correspondence.h>
#include <pcl/recognition/cg/geometric_consistency.h>
#include <pcl/recognition/cg/hough_3d.h>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <vector>

using Cloud = pcl::PointCloud<pcl::PointXYZ>;
using RfCloud = pcl::PointCloud<pcl::ReferenceFrame>;

static void read_points(std::istream &in, int n, Cloud &pts, RfCloud &rf) {
  pts.resize(n);
  rf.resize(n);
  for (int i = 0; i < n; ++i) {
    in >> pts[i].x >> pts[i].y >> pts[i].z;
    for (int a = 0; a < 3; ++a) in >> rf[i].x_axis[a];
    for (int a = 0; a < 3; ++a) in >> rf[i].y_axis[a];
    for (int a = 0; a < 3; ++a) in >> rf[i].z_axis[a];
  }
}

static void write_clusters(std::ostream &out, const char *name,
                           const std::vector<Eigen::Matrix4f, Eigen::aligned_allocator<Eigen::Matrix4f>> &T,
                           const std::vector<pcl::Correspondences> &clusters) {
  out << name << " " << clusters.size() << "\n";
  for (std::size_t k = 0; k < clusters.size(); ++k) {
    out << "cluster " << k << " " << clusters[k].size() << "\n";
    for (const auto &c : clusters[k]) out << c.index_query << " " << c.index_match << "\n";
    out.precision(9);
    for (int r = 0; r < 4; ++r)
      out << T[k](r, 0) << " " << T[k](r, 1) << " " << T[k](r, 2) << " " << T[k](r, 3) << "\n";
  }
}

int main(int argc, char **argv) {
  if (argc != 3) {
    std::cerr << "usage: pcl_grouping INPUT OUTPUT\n";
    return 2;
  }
  std::srand(0);
  std::ifstream in(argv[1]);
  int n_model, n_scene, n_corr, gc_threshold;
  double gc_size, hough_bin, rel;
  in >> n_model >> n_scene >> n_corr >> gc_size >> gc_threshold >> hough_bin >> rel;
  Cloud::Ptr model(new Cloud), scene(new Cloud);
  RfCloud::Ptr model_rf(new RfCloud), scene_rf(new RfCloud);
  read_points(in, n_model, *model, *model_rf);
  read_points(in, n_scene, *scene, *scene_rf);
  pcl::CorrespondencesPtr corrs(new pcl::Correspondences);
  for (int i = 0; i < n_corr; ++i) {
    int mi, si;
    float d;
    in >> mi >> si >> d;
    corrs->push_back(pcl::Correspondence(mi, si, d));
  }
  std::ofstream out(argv[2]);

  std::vector<Eigen::Matrix4f, Eigen::aligned_allocator<Eigen::Matrix4f>> T;
  std::vector<pcl::Correspondences> clusters;
  pcl::GeometricConsistencyGrouping<pcl::PointXYZ, pcl::PointXYZ> gc;
  gc.setGCSize(gc_size);
  gc.setGCThreshold(gc_threshold);
  gc.setInputCloud(model);
  gc.setSceneCloud(scene);
  gc.setModelSceneCorrespondences(corrs);
  gc.recognize(T, clusters);
  write_clusters(out, "gc", T, clusters);

  T.clear();
  clusters.clear();
  pcl::Hough3DGrouping<pcl::PointXYZ, pcl::PointXYZ, pcl::ReferenceFrame, pcl::ReferenceFrame> hg;
  hg.setHoughBinSize(hough_bin);
  hg.setHoughThreshold(-rel);  // in [-1, 0): relative to the largest bin
  hg.setUseInterpolation(true);
  hg.setUseDistanceWeight(false);
  hg.setInputCloud(model);
  hg.setInputRf(model_rf);
  hg.setSceneCloud(scene);
  hg.setSceneRf(scene_rf);
  hg.setModelSceneCorrespondences(corrs);
  hg.recognize(T, clusters);
  write_clusters(out, "hg", T, clusters);
  return 0;
}
