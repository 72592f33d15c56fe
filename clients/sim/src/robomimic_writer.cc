#include "omnid/sim/robomimic_writer.h"

#include <hdf5.h>

#include <algorithm>
#include <cstring>

namespace omnid::sim {
namespace {

// Dataset of `type` with dims (T, ...), chunked by up to 16 steps and gzip-compressed.
bool WriteDataset(hid_t group, const std::string& name, hid_t type,
                  const std::vector<hsize_t>& dims, const void* data, std::string* error) {
  const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
  const hid_t props = H5Pcreate(H5P_DATASET_CREATE);
  std::vector<hsize_t> chunk = dims;
  chunk[0] = std::min<hsize_t>(dims[0], 16);
  H5Pset_chunk(props, static_cast<int>(chunk.size()), chunk.data());
  H5Pset_deflate(props, 4);
  const hid_t set = H5Dcreate2(group, name.c_str(), type, space, H5P_DEFAULT, props, H5P_DEFAULT);
  const bool ok = set >= 0 && H5Dwrite(set, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0;
  if (set >= 0) H5Dclose(set);
  H5Pclose(props);
  H5Sclose(space);
  if (!ok) *error = "HDF5: cannot write dataset " + name;
  return ok;
}

void AttrNumbers(hid_t obj, const std::string& name, hid_t type, const void* values, hsize_t n) {
  const hid_t space = n == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, &n, nullptr);
  const hid_t attr = H5Acreate2(obj, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
  H5Awrite(attr, type, values);
  H5Aclose(attr);
  H5Sclose(space);
}

void AttrDouble(hid_t obj, const std::string& name, double v) {
  AttrNumbers(obj, name, H5T_NATIVE_DOUBLE, &v, 0);
}
void AttrInt(hid_t obj, const std::string& name, long long v) {
  AttrNumbers(obj, name, H5T_NATIVE_LLONG, &v, 0);
}

// Variable-length UTF-8 string, which h5py reads back as str (robomimic json.loads it).
void AttrString(hid_t obj, const std::string& name, const std::string& value) {
  const hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, H5T_VARIABLE);
  H5Tset_cset(type, H5T_CSET_UTF8);
  const hid_t space = H5Screate(H5S_SCALAR);
  const hid_t attr = H5Acreate2(obj, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
  const char* text = value.c_str();
  H5Awrite(attr, type, &text);
  H5Aclose(attr);
  H5Sclose(space);
  H5Tclose(type);
}

void AttrJson(hid_t obj, const std::string& name, const nlohmann::json& v) {
  if (v.is_string()) return AttrString(obj, name, v.get<std::string>());
  if (v.is_boolean()) return AttrInt(obj, name, v.get<bool>() ? 1 : 0);
  if (v.is_number_integer()) return AttrInt(obj, name, v.get<long long>());
  if (v.is_number()) return AttrDouble(obj, name, v.get<double>());
  if (v.is_array() && !v.empty() && v[0].is_number()) {
    std::vector<double> xs;
    for (const auto& x : v) xs.push_back(x.get<double>());
    return AttrNumbers(obj, name, H5T_NATIVE_DOUBLE, xs.data(), xs.size());
  }
  AttrString(obj, name, v.dump());
}

void CameraAttrs(hid_t obj, const CameraView& v) {
  const double k[4] = {v.intrinsics.fx, v.intrinsics.fy, v.intrinsics.cx, v.intrinsics.cy};
  AttrNumbers(obj, v.name + "_intrinsics", H5T_NATIVE_DOUBLE, k, 4);
  // 4x4 as a 2-D attribute
  const hsize_t dims[2] = {4, 4};
  const hid_t space = H5Screate_simple(2, dims, nullptr);
  const hid_t attr = H5Acreate2(obj, (v.name + "_extrinsics").c_str(), H5T_NATIVE_DOUBLE, space,
                                H5P_DEFAULT, H5P_DEFAULT);
  H5Awrite(attr, H5T_NATIVE_DOUBLE, v.world_from_camera.data());
  H5Aclose(attr);
  H5Sclose(space);
}

bool WriteStrings(hid_t group, const std::string& name, const std::vector<std::string>& values) {
  size_t width = 1;
  for (const auto& v : values) width = std::max(width, v.size());
  std::vector<char> buf(std::max<size_t>(1, values.size()) * width, '\0');
  for (size_t i = 0; i < values.size(); ++i)
    std::memcpy(buf.data() + i * width, values[i].data(), values[i].size());
  const hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, width);
  H5Tset_strpad(type, H5T_STR_NULLPAD);
  const hsize_t n = values.size();
  const hid_t space = H5Screate_simple(1, &n, nullptr);
  const hid_t set =
      H5Dcreate2(group, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  const bool ok =
      set >= 0 && (n == 0 || H5Dwrite(set, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) >= 0);
  if (set >= 0) H5Dclose(set);
  H5Sclose(space);
  H5Tclose(type);
  return ok;
}

// actions, rewards, dones, states and the robot's low-dimensional observations.
bool WriteSteps(hid_t g, hid_t obs, const Demonstration& demo, std::string* error) {
  const hsize_t T = demo.actions.size();
  bool ok = true;
  std::vector<float> actions;
  for (const Action& a : demo.actions) actions.insert(actions.end(), a.begin(), a.end());
  ok = ok && WriteDataset(g, "actions", H5T_NATIVE_FLOAT, {T, kActionDim}, actions.data(), error);

  std::vector<float> rewards(T, 0.f);
  std::vector<std::uint8_t> dones(T, 0);
  if (demo.success) rewards.back() = 1.f;
  dones.back() = 1;
  ok = ok && WriteDataset(g, "rewards", H5T_NATIVE_FLOAT, {T}, rewards.data(), error);
  ok = ok && WriteDataset(g, "dones", H5T_NATIVE_UINT8, {T}, dones.data(), error);

  const hsize_t state_dim = demo.states.front().size();
  std::vector<double> states;
  for (const auto& s : demo.states) states.insert(states.end(), s.begin(), s.end());
  ok = ok && WriteDataset(g, "states", H5T_NATIVE_DOUBLE, {T, state_dim}, states.data(), error);

  std::vector<float> eef, grip;
  for (const auto& f : demo.frames) {
    eef.insert(eef.end(), f.eef_pos.begin(), f.eef_pos.end());
    grip.push_back(f.gripper);
  }
  ok = ok && WriteDataset(obs, "eef_pos", H5T_NATIVE_FLOAT, {T, 3}, eef.data(), error);
  ok = ok && WriteDataset(obs, "gripper", H5T_NATIVE_FLOAT, {T, 1}, grip.data(), error);
  const ObservationFrame& first = demo.frames.front();
  if (first.joint_pos.empty()) return ok;
  // The arm, under robosuite's names.
  std::vector<float> jp, jv, quat, fingers;
  for (const auto& f : demo.frames) {
    jp.insert(jp.end(), f.joint_pos.begin(), f.joint_pos.end());
    jv.insert(jv.end(), f.joint_vel.begin(), f.joint_vel.end());
    quat.insert(quat.end(), f.eef_quat.begin(), f.eef_quat.end());
    fingers.insert(fingers.end(), f.finger_qpos.begin(), f.finger_qpos.end());
  }
  const hsize_t nj = first.joint_pos.size();
  ok = ok && WriteDataset(obs, "robot0_joint_pos", H5T_NATIVE_FLOAT, {T, nj}, jp.data(), error);
  ok = ok && WriteDataset(obs, "robot0_joint_vel", H5T_NATIVE_FLOAT, {T, nj}, jv.data(), error);
  ok = ok && WriteDataset(obs, "robot0_eef_pos", H5T_NATIVE_FLOAT, {T, 3}, eef.data(), error);
  ok = ok && WriteDataset(obs, "robot0_eef_quat", H5T_NATIVE_FLOAT, {T, 4}, quat.data(), error);
  return ok &&
         WriteDataset(obs, "robot0_gripper_qpos", H5T_NATIVE_FLOAT, {T, 2}, fingers.data(), error);
}

// The task objects' poses: all of them in `object`, and each one's <name>_pos / _quat.
bool WriteObjects(hid_t obs, const Demonstration& demo, std::string* error) {
  const hsize_t T = demo.actions.size();
  const ObservationFrame& first = demo.frames.front();
  const hsize_t nobj = first.objects.size();
  if (nobj == 0) return true;
  std::vector<float> object;
  for (const auto& f : demo.frames)
    for (const auto& o : f.objects) {
      for (double c : o.pos) object.push_back(static_cast<float>(c));
      for (double c : o.quat) object.push_back(static_cast<float>(c));
    }
  bool ok = WriteDataset(obs, "object", H5T_NATIVE_FLOAT, {T, 7 * nobj}, object.data(), error);
  for (hsize_t k = 0; k < nobj; ++k) {
    std::vector<float> pos, quat;
    for (const auto& f : demo.frames) {
      for (double c : f.objects[k].pos) pos.push_back(static_cast<float>(c));
      for (double c : f.objects[k].quat) quat.push_back(static_cast<float>(c));
    }
    ok = ok && WriteDataset(obs, first.objects[k].name + "_pos", H5T_NATIVE_FLOAT, {T, 3},
                            pos.data(), error);
    ok = ok && WriteDataset(obs, first.objects[k].name + "_quat", H5T_NATIVE_FLOAT, {T, 4},
                            quat.data(), error);
  }
  return ok;
}

// Camera v's RGB, depth, mask (when rendered) and extrinsics over the episode.
bool WriteView(hid_t obs, const Demonstration& demo, size_t v, std::string* error) {
  const hsize_t T = demo.actions.size();
  const ObservationFrame& first = demo.frames.front();
  const CameraView& view0 = first.views[v];
  const hsize_t h = view0.intrinsics.height, w = view0.intrinsics.width;
  std::vector<std::uint8_t> rgb, mask;
  std::vector<float> depth, extr;
  const bool masks = !view0.mask.empty();
  rgb.reserve(T * h * w * 3);
  depth.reserve(T * h * w);
  for (const auto& f : demo.frames) {
    if (f.views.size() != first.views.size()) {
      *error = "frames differ in their cameras";
      return false;
    }
    const CameraView& cv = f.views[v];
    rgb.insert(rgb.end(), cv.rgb.begin(), cv.rgb.end());
    depth.insert(depth.end(), cv.depth.begin(), cv.depth.end());
    if (masks && cv.mask.size() != view0.mask.size()) {
      *error = "frames differ in their masks";
      return false;
    }
    mask.insert(mask.end(), cv.mask.begin(), cv.mask.end());
    for (double c : cv.world_from_camera) extr.push_back(static_cast<float>(c));
  }
  bool ok =
      WriteDataset(obs, view0.name + "_rgb", H5T_NATIVE_UINT8, {T, h, w, 3}, rgb.data(), error);
  ok = ok &&
       WriteDataset(obs, view0.name + "_depth", H5T_NATIVE_FLOAT, {T, h, w}, depth.data(), error);
  if (masks)
    ok = ok &&
         WriteDataset(obs, view0.name + "_mask", H5T_NATIVE_UINT8, {T, h, w}, mask.data(), error);
  return ok && WriteDataset(obs, view0.name + "_extrinsics", H5T_NATIVE_FLOAT, {T, 4, 4},
                            extr.data(), error);
}

}  // namespace

std::unique_ptr<RobomimicWriter> RobomimicWriter::Create(const std::string& path,
                                                         const nlohmann::json& env_args,
                                                         const nlohmann::json& settings,
                                                         std::string* error) {
  std::unique_ptr<RobomimicWriter> w(new RobomimicWriter());
  w->file_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (w->file_ < 0) {
    *error = "cannot create " + path;
    return nullptr;
  }
  w->data_ = H5Gcreate2(w->file_, "data", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  AttrString(w->data_, "env_args", env_args.dump());
  for (const auto& [key, value] : settings.items()) AttrJson(w->data_, key, value);
  return w;
}

RobomimicWriter::~RobomimicWriter() {
  std::string ignored;
  Close(&ignored);
}

bool RobomimicWriter::Write(const Demonstration& demo, std::string* error) {
  const hsize_t T = demo.actions.size();
  if (T == 0 || demo.frames.size() != T || demo.states.size() != T) {
    *error = "demonstration is empty or its frames/actions/states differ in length";
    return false;
  }
  const ObservationFrame& first = demo.frames.front();
  if (first.views.empty()) {
    *error = "demonstration frames carry no images";
    return false;
  }
  const std::string name = "demo_" + std::to_string(names_.size());
  const hid_t g = H5Gcreate2(data_, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  const hid_t obs = H5Gcreate2(g, "obs", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  bool ok = WriteSteps(g, obs, demo, error) && WriteObjects(obs, demo, error);
  for (size_t v = 0; ok && v < first.views.size(); ++v) {
    ok = WriteView(obs, demo, v, error);
    if (!ok) break;
    CameraAttrs(g, first.views[v]);
    if (!camera_attrs_written_) CameraAttrs(data_, first.views[v]);
  }
  camera_attrs_written_ = true;
  AttrInt(g, "num_samples", static_cast<long long>(T));
  AttrInt(g, "seed", static_cast<long long>(demo.seed));
  AttrInt(g, "success", demo.success ? 1 : 0);
  H5Gclose(obs);
  H5Gclose(g);
  if (ok) {
    names_.push_back(name);
    total_samples_ += static_cast<long long>(T);
  }
  return ok;
}

bool RobomimicWriter::Close(std::string* error) {
  if (file_ < 0) return true;
  AttrInt(data_, "total", total_samples_);
  AttrInt(data_, "num_demos", static_cast<long long>(names_.size()));
  std::vector<std::string> train, valid;
  for (size_t i = 0; i < names_.size(); ++i) (i % 10 == 9 ? valid : train).push_back(names_[i]);
  const hid_t mask = H5Gcreate2(file_, "mask", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  const bool ok = WriteStrings(mask, "train", train) && WriteStrings(mask, "valid", valid);
  H5Gclose(mask);
  H5Gclose(data_);
  const bool closed = H5Fclose(file_) >= 0;
  file_ = data_ = -1;
  if (!ok || !closed) *error = "HDF5: cannot finish the file";
  return ok && closed;
}

}  // namespace omnid::sim
