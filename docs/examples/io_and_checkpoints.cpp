// The guide's I/O example (docs/guide/io-and-checkpoints.md): a module's
// weights through safetensors, a file read three ways (zero-copy view, copy,
// converted copy), .npy arrays, and checkpoints in a CheckpointManager folder
// that keeps the last two and skips an unreadable one. ctest runs it; it exits
// non-zero, naming the check, if any of them fails.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <strata/io.hpp>
#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;
namespace fs = std::filesystem;

using guide::expect;
using guide::failures;
using guide::throws;

namespace {
bool same_weights(const nn::Module<float>& a, const nn::Module<float>& b) {
  auto pa = a.parameters(), pb = b.parameters();
  if (pa.size() != pb.size()) return false;
  for (std::size_t i = 0; i < pa.size(); ++i)
    if (pa[i].to_vector() != pb[i].to_vector()) return false;
  return true;
}
}  // namespace

int main() {
  const fs::path dir = fs::temp_directory_path() / ("strata-guide-io-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  Generator g0(0), g1(1);
  nn::MLP<float> net(3, 8, g0), other(3, 8, g1);

  // ---- a module's weights as safetensors, with metadata
  const std::string weights = (dir / "mlp.safetensors").string();
  io::save_safetensors(weights, net.state_dict(), {{"format", "pt"}});
  other.load_state_dict(io::load_safetensors<float>(weights));
  expect(same_weights(net, other), "safetensors round trip of a state dict");

  // ---- one file, read three ways
  {
    io::SafetensorsFile f(weights);
    expect(f.keys() == std::vector<std::string>{"fc1.bias", "fc1.weight", "fc2.bias", "fc2.weight"},
           "keys() are sorted");
    expect(f.dtype("fc1.weight") == io::FileDtype::f32 && f.shape("fc1.weight") == std::vector<int64_t>{8, 3} &&
               f.metadata().at("format") == "pt",
           "dtype, shape and metadata");
    Tensor<float> view = f.view<float>("fc1.weight");      // zero-copy: the file's pages, copy-on-write
    Tensor<float> copy = f.get<float>("fc1.weight");       // a copy in fresh memory
    Tensor<double> wide = f.get_as<double>("fc1.weight");  // a copy converted from F32
    expect(view.to_vector() == net.fc1->weight.to_vector() && copy.to_vector() == view.to_vector() &&
               wide.to<float>().to_vector() == view.to_vector(),
           "view, get and get_as agree");
    expect(throws<DtypeError>([&] { (void)f.get<double>("fc1.weight"); }), "get<T> needs the file's dtype");
  }

  // ---- several element types in one file: type-erased entries
  {
    const std::string mixed = (dir / "mixed.safetensors").string();
    io::save_safetensors(mixed, std::vector<io::TensorEntry>{
                                    io::TensorEntry::from("x", arange<float>(4)),
                                    io::TensorEntry::from("index", tensor<int64_t>({3, 1, 2})),
                                });
    io::SafetensorsFile f(mixed);
    expect(f.get<int64_t>("index").to_vector() == std::vector<int64_t>{3, 1, 2} &&
               f.dtype("x") == io::FileDtype::f32,
           "a file of float32 and int64 tensors");
  }

  // ---- .npy: numpy's own layout, byte for byte
  {
    const std::string npy = (dir / "a.npy").string();
    Tensor<float> a = arange<float>(6).reshape({2, 3});
    io::save_npy(npy, a.transpose(0, 1));  // written in C order, whatever the strides
    Tensor<float> back = io::load_npy<float>(npy);
    expect(back.shape() == Shape{3, 2} && back.to_vector() == a.transpose(0, 1).to_vector(), "npy round trip");
    expect(io::load_npy_as<int64_t>(npy).to_vector() == std::vector<int64_t>{0, 3, 1, 4, 2, 5}, "load_npy_as");
    expect(throws<DtypeError>([&] { (void)io::load_npy<double>(npy); }), "load_npy<T> needs the file's dtype");
  }

  // ---- a checkpoint: named tensors by section, plus JSON metadata
  io::CheckpointData data;
  data.add("model.", net.state_dict());
  data.meta["config"] = {{"hidden", 8}};
  const std::string single = (dir / "one.safetensors").string();
  io::save_checkpoint(single, data);  // written to a temporary file, fsync'ed, renamed over the target
  {
    io::CheckpointFile f(single);
    nn::MLP<float> restored(3, 8, g1);
    restored.load_state_dict(f.section<float>("model."));
    expect(same_weights(net, restored) && f.meta()["config"]["hidden"] == 8, "checkpoint: section and meta");
  }
  expect(throws<IoError>([&] { io::CheckpointFile f(weights); }), "a plain weights file is not a checkpoint");

  // ---- a folder of checkpoints: keep the last two, find the newest that opens
  {
    io::CheckpointManager manager((dir / "checkpoints").string(), /*keep_last=*/2);
    for (int64_t step : {100, 200, 300}) manager.save(step, data);
    expect(manager.steps() == std::vector<int64_t>{200, 300}, "keep_last = 2 pruned step 100");
    expect(fs::path(manager.path_for(300)).filename() == "checkpoint-000000300.safetensors", "file names");
    fs::resize_file(manager.path_for(300), 100);  // a damaged newest checkpoint
    expect(manager.latest() == manager.path_for(200), "latest() passes over a file that does not open");
  }

  // ---- a folder that appears whole: staged beside its target, renamed into place
  const fs::path out = dir / "dataset";
  {
    io::StagedFolder folder(out.string());  // refuses a target that exists and is not empty
    io::write_json_file((folder.path() / "manifest.json").string(), nlohmann::json{{"files", {"a.bin"}}});
    expect(!fs::exists(out), "nothing at the target before commit()");
    folder.commit();
  }
  expect(io::read_json_file((out / "manifest.json").string())["files"][0] == "a.bin", "the committed folder");
  {
    std::string text = io::read_file((out / "manifest.json").string());
    text[text.find("a.bin")] = 'b';  // one changed byte
    io::write_file((out / "manifest.json").string(), text);
  }
  expect(throws<IoError>([&] { io::read_json_file((out / "manifest.json").string()); }),
         "a JSON file whose bytes disagree with its digest");

  fs::remove_all(dir);
  if (failures) return 1;
  std::printf("io and checkpoints: all checks passed\n");
  return 0;
}
