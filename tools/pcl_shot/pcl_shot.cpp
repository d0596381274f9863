// Reference SHOT / CSHOT descriptors and SHOT local reference frames from PCL,
// written as text for the taskpose test fixtures.
//
// usage: pcl_shot INPUT.txt OUTPUT_PREFIX
// INPUT.txt: a line "N K radius", then N lines "x y z nx ny nz r g b" (metres,
// unit normals, 0-255 colour), then K lines with one keypoint index each.
// Writes OUTPUT_PREFIX.lrf.txt (K lines: x axis, y axis, z axis),
// OUTPUT_PREFIX.shot.txt (K lines of 352 values) and OUTPUT_PREFIX.cshot.txt
// (K lines of 1344 values).
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>

#include <pcl/features/shot.h>
#include <pcl/features/shot_lrf.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: pcl_shot INPUT.txt OUTPUT_PREFIX\n";
    return 2;
  }
  std::ifstream in(argv[1]);
  std::size_t n = 0, k = 0;
  double radius = 0.0;
  if (!(in >> n >> k >> radius)) {
    std::cerr << "bad header\n";
    return 2;
  }
  pcl::PointCloud<pcl::PointXYZRGBA>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZRGBA>);
  pcl::PointCloud<pcl::PointXYZ>::Ptr xyz(new pcl::PointCloud<pcl::PointXYZ>);
  pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
  cloud->resize(n);
  xyz->resize(n);
  normals->resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    float x, y, z, nx, ny, nz;
    int r, g, b;
    in >> x >> y >> z >> nx >> ny >> nz >> r >> g >> b;
    auto& p = (*cloud)[i];
    p.x = x; p.y = y; p.z = z;
    p.r = static_cast<std::uint8_t>(r); p.g = static_cast<std::uint8_t>(g);
    p.b = static_cast<std::uint8_t>(b); p.a = 255;
    (*xyz)[i].x = x; (*xyz)[i].y = y; (*xyz)[i].z = z;
    (*normals)[i].normal_x = nx; (*normals)[i].normal_y = ny; (*normals)[i].normal_z = nz;
  }
  pcl::IndicesPtr keypoints(new pcl::Indices);
  for (std::size_t i = 0; i < k; ++i) {
    int idx;
    in >> idx;
    keypoints->push_back(idx);
  }
  if (!in) {
    std::cerr << "truncated input\n";
    return 2;
  }

  pcl::PointCloud<pcl::ReferenceFrame> frames;
  pcl::SHOTLocalReferenceFrameEstimation<pcl::PointXYZ, pcl::ReferenceFrame> lrf;
  lrf.setInputCloud(xyz);
  lrf.setIndices(keypoints);
  lrf.setRadiusSearch(radius);
  lrf.compute(frames);

  pcl::PointCloud<pcl::SHOT352> shot;
  pcl::SHOTEstimation<pcl::PointXYZ, pcl::Normal, pcl::SHOT352> est;
  est.setInputCloud(xyz);
  est.setIndices(keypoints);
  est.setInputNormals(normals);
  est.setRadiusSearch(radius);
  est.compute(shot);

  pcl::PointCloud<pcl::SHOT1344> cshot;
  pcl::SHOTColorEstimation<pcl::PointXYZRGBA, pcl::Normal, pcl::SHOT1344> cest;
  cest.setInputCloud(cloud);
  cest.setIndices(keypoints);
  cest.setInputNormals(normals);
  cest.setRadiusSearch(radius);
  cest.compute(cshot);

  std::string prefix(argv[2]);
  FILE* f = std::fopen((prefix + ".lrf.txt").c_str(), "w");
  for (const auto& fr : frames) {
    for (int d = 0; d < 3; ++d) std::fprintf(f, "%.9g ", fr.x_axis[d]);
    for (int d = 0; d < 3; ++d) std::fprintf(f, "%.9g ", fr.y_axis[d]);
    for (int d = 0; d < 3; ++d) std::fprintf(f, "%.9g ", fr.z_axis[d]);
    std::fprintf(f, "\n");
  }
  std::fclose(f);
  f = std::fopen((prefix + ".shot.txt").c_str(), "w");
  for (const auto& s : shot) {
    for (int d = 0; d < 352; ++d) std::fprintf(f, "%.7g ", s.descriptor[d]);
    std::fprintf(f, "\n");
  }
  std::fclose(f);
  f = std::fopen((prefix + ".cshot.txt").c_str(), "w");
  for (const auto& s : cshot) {
    for (int d = 0; d < 1344; ++d) std::fprintf(f, "%.7g ", s.descriptor[d]);
    std::fprintf(f, "\n");
  }
  std::fclose(f);
  return 0;
}
