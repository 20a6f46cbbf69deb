// Output folders that appear whole or not at all: committed folders hold
// what was staged, failed runs leave nothing, killed runs leave a staged
// folder the next writer removes, and existing targets are refused or
// replaced as asked.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <set>
#include <stdexcept>
#include <string>

#include <strata/io/staged_folder.hpp>

namespace fs = std::filesystem;
using namespace strata;

namespace {

fs::path parent_dir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("strata-staged-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::set<std::string> names(const fs::path& dir) {
  std::set<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) out.insert(e.path().filename().string());
  return out;
}

TEST(StagedFolder, CommitPublishesTheWholeFolderAndNothingBefore) {
  const fs::path parent = parent_dir("commit");
  const fs::path target = parent / "data";
  {
    io::StagedFolder out(target.string() + "/");  // a trailing slash names the same folder
    EXPECT_EQ(out.target(), target);
    io::write_file((out.path() / "a.txt").string(), "a");
    fs::create_directories(out.path() / "sub");
    io::write_file((out.path() / "sub" / "b.txt").string(), "b");
    EXPECT_FALSE(fs::exists(target)) << "nothing at the target before commit";
    out.commit();
    EXPECT_TRUE(out.committed());
    EXPECT_THROW(out.commit(), IoError);
  }
  EXPECT_EQ(names(parent), (std::set<std::string>{"data"}));
  EXPECT_EQ(io::read_file((target / "sub" / "b.txt").string()), "b");
  fs::remove_all(parent);
}

TEST(StagedFolder, AFailedRunLeavesNothingAndAnEmptyTargetIsFilled) {
  const fs::path parent = parent_dir("fail");
  const fs::path target = parent / "out";
  try {
    io::StagedFolder out(target);
    io::write_file((out.path() / "half.txt").string(), "half");
    throw std::runtime_error("the run fails");
  } catch (const std::runtime_error&) {
  }
  EXPECT_TRUE(names(parent).empty()) << "the staged files went with the failure";
  fs::create_directories(target);  // an empty folder is a valid target
  io::StagedFolder out(target);
  io::write_file((out.path() / "x.txt").string(), "x");
  out.commit();
  EXPECT_EQ(names(target), (std::set<std::string>{"x.txt"}));
  fs::remove_all(parent);
}

TEST(StagedFolder, ANonEmptyTargetIsRefusedBeforeAnyWorkOrReplacedWhole) {
  const fs::path parent = parent_dir("existing");
  const fs::path target = parent / "out";
  fs::create_directories(target);
  io::write_file((target / "old.txt").string(), "old");
  try {
    io::StagedFolder refused(target);
    ADD_FAILURE() << "a non-empty target was accepted";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find(target.string()), std::string::npos) << e.what();
  }
  io::write_file((parent / "file").string(), "f");
  EXPECT_THROW(io::StagedFolder(parent / "file", io::StagedFolder::Existing::replace), IoError) << "not a folder";
  EXPECT_EQ(names(parent), (std::set<std::string>{"file", "out"})) << "refusals stage nothing";
  {
    io::StagedFolder out(target, io::StagedFolder::Existing::replace);
    io::write_file((out.path() / "new.txt").string(), "new");
    EXPECT_EQ(names(target), (std::set<std::string>{"old.txt"})) << "the old folder stays until commit";
    out.commit();
  }
  EXPECT_EQ(names(target), (std::set<std::string>{"new.txt"}));
  EXPECT_EQ(names(parent), (std::set<std::string>{"file", "out"})) << "the old folder is gone, not left aside";
  fs::remove_all(parent);
}

// A target that is a link to a folder is the folder it leads to.
TEST(StagedFolder, ASymlinkedTargetIsFilledWhereItLeads) {
  const fs::path parent = parent_dir("symlink");
  fs::create_directories(parent / "disk" / "data");
  fs::create_directory_symlink(parent / "disk" / "data", parent / "data");
  {
    io::StagedFolder out(parent / "data");
    EXPECT_EQ(out.target(), fs::canonical(parent / "disk" / "data"));
    io::write_file((out.path() / "x.txt").string(), "x");
    out.commit();
  }
  EXPECT_TRUE(fs::is_symlink(parent / "data")) << "the link stays a link";
  EXPECT_EQ(names(parent / "disk" / "data"), (std::set<std::string>{"x.txt"}));
  EXPECT_EQ(names(parent / "disk"), (std::set<std::string>{"data"})) << "nothing staged or set aside is left";
  fs::remove(parent / "data");
  fs::create_directory_symlink(parent / "nowhere", parent / "data");
  EXPECT_THROW(io::StagedFolder(parent / "data"), IoError);
  fs::remove_all(parent);
}

// A writer killed outright (here: a child that exits without committing or
// unwinding) leaves its staged folder; the next writer beside it removes it.
TEST(StagedFolder, AKilledWritersStagedFolderGoesWithTheNextWriter) {
  const fs::path parent = parent_dir("killed");
  const fs::path target = parent / "tokens";
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    auto* out = new io::StagedFolder(target);  // never destroyed: as if killed
    io::write_file((out->path() / "tokens_00000.safetensors").string(), "partial");
    _exit(0);
  }
  int status = 0;
  waitpid(child, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  const std::string left = target.filename().string() + ".tmp-" + io::temp_host_name() + "-" + std::to_string(child);
  EXPECT_EQ(names(parent), (std::set<std::string>{left})) << "the dead writer's staged folder, and no target";
  io::StagedFolder out(target);
  EXPECT_EQ(names(parent).count(left), 0u) << "removed by the next writer";
  out.commit();
  EXPECT_EQ(names(parent), (std::set<std::string>{"tokens"}));
  EXPECT_TRUE(fs::is_empty(target));
  fs::remove_all(parent);
}

}  // namespace
