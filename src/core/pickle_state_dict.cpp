#include "pickle_state_dict.hpp"

#include <cstring>
#include <map>
#include <memory>
#include <unordered_map>

#include "featurebooster/core/error.hpp"

namespace featurebooster::detail {
namespace {

// The few Python values a state_dict pickle builds.
struct Value;
using ValuePtr = std::shared_ptr<Value>;
struct Value {
  enum class Kind {
    kNone,
    kBool,
    kInt,
    kFloat,
    kString,
    kTuple,
    kList,
    kDict,
    kGlobal,
    kStorage,
    kTensor
  };
  Kind kind = Kind::kNone;
  std::int64_t integer = 0;
  double real = 0.0;
  std::string text;             // string; global "module.name"; storage type
  std::vector<ValuePtr> items;  // tuple, list; dict as key, value, key, value, ...
  PickledTensor tensor;         // storage (key, type, numel) and tensor
};

ValuePtr make_value(Value::Kind kind) {
  auto v = std::make_shared<Value>();
  v->kind = kind;
  return v;
}

// Globals a state_dict needs. Everything else is refused before anything is built.
constexpr const char* kOrderedDict = "collections.OrderedDict";
constexpr const char* kRebuildTensor = "torch._utils._rebuild_tensor_v2";
constexpr const char* kRebuildParameter = "torch._utils._rebuild_parameter";
constexpr const char* kFloatStorage = "torch.FloatStorage";

constexpr std::size_t kMaxStack = 1U << 20;
constexpr std::size_t kMaxMemo = 1U << 22;
constexpr int kMaxRank = 8;
// The memory the values built may hold. A state_dict's pickle builds a few kilobytes per
// tensor (the authors' SIFT+Boost-F: 13 KB of pickle); a crafted one could build hundreds of
// bytes per pickle byte, and a deflated data.pkl may be a thousand times its file.
constexpr std::size_t kMaxMemory = std::size_t{64} << 20;

class Machine {
 public:
  Machine(const std::vector<unsigned char>& bytes, const std::string& label)
      : bytes_(bytes), label_(label) {}
  // Containers are emptied one by one: a crafted pickle's cycles cannot leak, and deeply
  // nested values are not freed by deep recursion.
  ~Machine() {
    for (auto& c : containers_) c->items.clear();
  }
  Machine(const Machine&) = delete;
  Machine& operator=(const Machine&) = delete;

  ValuePtr run() {
    while (true) {
      op_offset_ = pos_;
      const unsigned char op = take(1)[0];
      if (op == '.') break;
      step(op);
      if (stack_.size() > kMaxStack || memo_.size() > kMaxMemo) fail("pickle is too large");
    }
    if (stack_.size() != 1) fail("pickle ends with " + std::to_string(stack_.size()) + " values");
    return stack_.back();
  }

 private:
  void charge(std::size_t bytes) {
    memory_ += bytes;
    if (memory_ > kMaxMemory) {
      fail("pickle builds more than " + std::to_string(kMaxMemory >> 20) +
           " MiB of values; a state_dict of tensors needs far less");
    }
  }

  [[noreturn]] void fail(const std::string& what) const {
    throw Error(label_ + ": " + what + " (pickle byte offset " + std::to_string(op_offset_) + ")");
  }

  const unsigned char* take(std::size_t n) {
    if (n > bytes_.size() || pos_ > bytes_.size() - n) fail("pickle is truncated");
    const unsigned char* p = bytes_.data() + pos_;
    pos_ += n;
    return p;
  }
  std::uint64_t take_le(int width) {
    const unsigned char* p = take(static_cast<std::size_t>(width));
    std::uint64_t v = 0;
    for (int i = width - 1; i >= 0; --i) v = (v << 8) | p[i];
    return v;
  }
  std::string take_line() {
    std::string s;
    while (true) {
      const char ch = static_cast<char>(take(1)[0]);
      if (ch == '\n') return s;
      s += ch;
      if (s.size() > 256) fail("overlong GLOBAL name");
    }
  }
  std::string take_string(std::uint64_t n) {
    if (n > bytes_.size()) fail("string length exceeds the pickle");
    const unsigned char* p = take(static_cast<std::size_t>(n));
    return std::string(reinterpret_cast<const char*>(p), static_cast<std::size_t>(n));
  }

  ValuePtr pop() {
    if (stack_.empty() || (!marks_.empty() && stack_.size() <= marks_.back())) {
      fail("pickle stack underflow");
    }
    ValuePtr v = stack_.back();
    stack_.pop_back();
    return v;
  }
  ValuePtr& top() {
    if (stack_.empty()) fail("pickle stack underflow");
    return stack_.back();
  }
  std::vector<ValuePtr> pop_to_mark() {
    if (marks_.empty()) fail("pickle has no MARK");
    const std::size_t mark = marks_.back();
    marks_.pop_back();
    std::vector<ValuePtr> items(stack_.begin() + static_cast<std::ptrdiff_t>(mark), stack_.end());
    stack_.resize(mark);
    return items;
  }
  void push_tuple(std::vector<ValuePtr> items) {
    charge(items.size() * sizeof(ValuePtr));
    auto t = make(Value::Kind::kTuple);
    t->items = std::move(items);
    stack_.push_back(t);
  }
  void push_int(std::int64_t v) {
    auto i = make(Value::Kind::kInt);
    i->integer = v;
    stack_.push_back(i);
  }
  void push_string(std::string s) {
    charge(s.size());
    auto v = make(Value::Kind::kString);
    v->text = std::move(s);
    stack_.push_back(v);
  }
  void push_global(const std::string& module, const std::string& name) {
    const std::string full = module + "." + name;
    if (full != kOrderedDict && full != kRebuildTensor && full != kRebuildParameter &&
        full != kFloatStorage) {
      if (module == "torch" && name.size() > 7 &&
          name.compare(name.size() - 7, 7, "Storage") == 0) {
        fail("tensor storage " + full + " is not supported (float32 weights only)");
      }
      fail("pickle refers to '" + full +
           "', which a state_dict of tensors does not need; refusing to load it");
    }
    auto g = make(Value::Kind::kGlobal);
    g->text = full;
    stack_.push_back(g);
  }
  void memo_put(std::uint64_t key) {
    if (key > kMaxMemo) fail("memo index too large");
    charge(64);  // an unordered_map node, roughly
    memo_[key] = top();
  }
  void memo_get(std::uint64_t key) {
    const auto it = memo_.find(key);
    if (it == memo_.end()) fail("memo key " + std::to_string(key) + " is undefined");
    stack_.push_back(it->second);
  }
  void set_items(ValuePtr& dict, std::vector<ValuePtr>& kv) {
    if (dict->kind != Value::Kind::kDict) fail("SETITEM on something that is not a dict");
    if (kv.size() % 2 != 0) fail("SETITEMS with an odd number of values");
    charge(kv.size() * sizeof(ValuePtr));
    for (auto& v : kv) dict->items.push_back(v);
  }

  void step(unsigned char op);
  void reduce();
  void persistent_load();

  const std::vector<unsigned char>& bytes_;
  const std::string& label_;
  std::size_t pos_ = 0;
  std::size_t op_offset_ = 0;
  std::vector<ValuePtr> stack_;
  std::vector<std::size_t> marks_;
  std::unordered_map<std::uint64_t, ValuePtr> memo_;
  std::vector<ValuePtr> containers_;
  std::size_t memory_ = 0;  // bytes the values built so far hold, roughly

  ValuePtr make(Value::Kind kind) {
    charge(sizeof(Value) + 2 * sizeof(ValuePtr));  // the value, its control block, a reference
    ValuePtr v = make_value(kind);
    if (kind == Value::Kind::kTuple || kind == Value::Kind::kList || kind == Value::Kind::kDict) {
      containers_.push_back(v);
    }
    return v;
  }
};

std::int64_t as_int(const ValuePtr& v, const char* what, const std::string& label) {
  if (v->kind != Value::Kind::kInt) throw Error(label + ": " + what + " is not an integer");
  return v->integer;
}

std::vector<std::int64_t> as_int_tuple(const ValuePtr& v, const char* what,
                                       const std::string& label) {
  if (v->kind != Value::Kind::kTuple) throw Error(label + ": " + what + " is not a tuple");
  if (v->items.size() > kMaxRank) throw Error(label + ": " + what + " has too many dimensions");
  std::vector<std::int64_t> out;
  for (const auto& item : v->items) out.push_back(as_int(item, what, label));
  return out;
}

void Machine::step(unsigned char op) {
  switch (op) {
    case 0x80:
      take(1);
      break;  // PROTO
    case 0x95:
      take(8);
      break;  // FRAME
    case '(':
      marks_.push_back(stack_.size());
      break;  // MARK
    case ')':
      push_tuple({});
      break;  // EMPTY_TUPLE
    case 't':
      push_tuple(pop_to_mark());
      break;
    case 0x85: {
      auto a = pop();
      push_tuple({a});
      break;
    }
    case 0x86: {
      auto b = pop();
      auto a = pop();
      push_tuple({a, b});
      break;
    }
    case 0x87: {
      auto c = pop();
      auto b = pop();
      auto a = pop();
      push_tuple({a, b, c});
      break;
    }
    case ']':
      stack_.push_back(make(Value::Kind::kList));
      break;  // EMPTY_LIST
    case 'a': {
      auto v = pop();
      if (top()->kind != Value::Kind::kList) fail("APPEND to a non-list");
      charge(sizeof(ValuePtr));
      top()->items.push_back(v);
      break;
    }
    case 'e': {
      auto items = pop_to_mark();
      if (top()->kind != Value::Kind::kList) fail("APPENDS to a non-list");
      charge(items.size() * sizeof(ValuePtr));
      for (auto& v : items) top()->items.push_back(v);
      break;
    }
    case '}':
      stack_.push_back(make(Value::Kind::kDict));
      break;  // EMPTY_DICT
    case 's': {
      auto v = pop();
      auto k = pop();
      std::vector<ValuePtr> kv{k, v};
      set_items(top(), kv);
      break;
    }
    case 'u': {
      auto kv = pop_to_mark();
      set_items(top(), kv);
      break;
    }
    case 'q':
      memo_put(take_le(1));
      break;  // BINPUT
    case 'r':
      memo_put(take_le(4));
      break;  // LONG_BINPUT
    case 0x94:
      memo_put(memo_.size());
      break;  // MEMOIZE
    case 'h':
      memo_get(take_le(1));
      break;  // BINGET
    case 'j':
      memo_get(take_le(4));
      break;  // LONG_BINGET
    case 'K':
      push_int(static_cast<std::int64_t>(take_le(1)));
      break;
    case 'M':
      push_int(static_cast<std::int64_t>(take_le(2)));
      break;
    case 'J':
      push_int(static_cast<std::int32_t>(static_cast<std::uint32_t>(take_le(4))));
      break;
    case 0x8a: {  // LONG1: little-endian two's complement of n bytes
      const auto n = static_cast<int>(take_le(1));
      if (n > 8) fail("integer too large");
      std::uint64_t raw = n > 0 ? take_le(n) : 0;
      if (n > 0 && n < 8 && (raw >> (8 * n - 1)) != 0) raw |= ~std::uint64_t{0} << (8 * n);
      push_int(static_cast<std::int64_t>(raw));
      break;
    }
    case 'N':
      stack_.push_back(make(Value::Kind::kNone));
      break;
    case 0x88:
    case 0x89: {
      auto b = make(Value::Kind::kBool);
      b->integer = op == 0x88;
      stack_.push_back(b);
      break;
    }
    case 'G': {  // BINFLOAT, big-endian
      const unsigned char* p = take(8);
      std::uint64_t raw = 0;
      for (int i = 0; i < 8; ++i) raw = (raw << 8) | p[i];
      auto f = make(Value::Kind::kFloat);
      std::memcpy(&f->real, &raw, sizeof raw);
      stack_.push_back(f);
      break;
    }
    case 'X':
      push_string(take_string(take_le(4)));
      break;  // BINUNICODE
    case 0x8c:
      push_string(take_string(take_le(1)));
      break;  // SHORT_BINUNICODE
    case 0x8d:
      push_string(take_string(take_le(8)));
      break;  // BINUNICODE8
    case 'c': {
      std::string module = take_line();
      std::string name = take_line();
      push_global(module, name);
      break;
    }
    case 0x93: {  // STACK_GLOBAL
      auto name = pop();
      auto module = pop();
      if (name->kind != Value::Kind::kString || module->kind != Value::Kind::kString)
        fail("bad STACK_GLOBAL");
      push_global(module->text, name->text);
      break;
    }
    case 'R':
      reduce();
      break;
    case 'b': {  // BUILD: only a dict's state (torch's _metadata) is accepted, and ignored
      pop();
      if (top()->kind != Value::Kind::kDict) fail("BUILD on something that is not a dict");
      break;
    }
    case 'Q':
      persistent_load();
      break;  // BINPERSID
    default: {
      char hex[8];
      std::snprintf(hex, sizeof hex, "0x%02x", op);
      fail(std::string("unsupported pickle opcode ") + hex +
           "; a state_dict of tensors does not need it");
    }
  }
}

void Machine::reduce() {
  auto args = pop();
  auto callable = pop();
  if (callable->kind != Value::Kind::kGlobal || args->kind != Value::Kind::kTuple) {
    fail("REDUCE of something that is not an allowed global");
  }
  const auto& a = args->items;
  if (callable->text == kOrderedDict) {
    if (!a.empty()) fail("OrderedDict with arguments");
    stack_.push_back(make(Value::Kind::kDict));
  } else if (callable->text == kRebuildTensor) {
    if (a.size() < 4 || a[0]->kind != Value::Kind::kStorage) fail("malformed _rebuild_tensor_v2");
    auto t = make(Value::Kind::kTensor);
    charge(a[0]->tensor.storage_key.size() + a[0]->tensor.storage_type.size());
    t->tensor = a[0]->tensor;
    t->tensor.offset = as_int(a[1], "tensor offset", label_);
    t->tensor.shape = as_int_tuple(a[2], "tensor shape", label_);
    t->tensor.stride = as_int_tuple(a[3], "tensor stride", label_);
    charge((t->tensor.shape.size() + t->tensor.stride.size()) * sizeof(std::int64_t));
    if (t->tensor.shape.size() != t->tensor.stride.size())
      fail("tensor shape and stride differ in rank");
    stack_.push_back(t);
  } else if (callable->text == kRebuildParameter) {
    if (a.empty() || a[0]->kind != Value::Kind::kTensor) fail("malformed _rebuild_parameter");
    stack_.push_back(a[0]);
  } else {
    fail("REDUCE of '" + callable->text + "' is not allowed");
  }
}

void Machine::persistent_load() {
  auto pid = pop();
  // ('storage', <storage type>, key, location, numel)
  if (pid->kind != Value::Kind::kTuple || pid->items.size() != 5 ||
      pid->items[0]->kind != Value::Kind::kString || pid->items[0]->text != "storage" ||
      pid->items[1]->kind != Value::Kind::kGlobal || pid->items[2]->kind != Value::Kind::kString) {
    fail("unsupported persistent id (expected a torch storage reference)");
  }
  if (pid->items[1]->text != kFloatStorage)
    fail("storage type " + pid->items[1]->text + " is not supported");
  auto s = make(Value::Kind::kStorage);
  s->tensor.storage_type = "FloatStorage";
  charge(pid->items[2]->text.size());
  s->tensor.storage_key = pid->items[2]->text;
  s->tensor.storage_numel = as_int(pid->items[4], "storage size", label_);
  stack_.push_back(s);
}

// A state_dict is a dict of name -> tensor; accept also {"state_dict": {...}} wrappers.
const Value* find_state_dict(const Value& root, int depth = 0) {
  if (root.kind != Value::Kind::kDict || depth > 4) return nullptr;
  bool all_tensors = !root.items.empty();
  for (std::size_t i = 1; i < root.items.size(); i += 2) {
    all_tensors = all_tensors && root.items[i]->kind == Value::Kind::kTensor;
  }
  if (all_tensors) return &root;
  for (std::size_t i = 0; i + 1 < root.items.size(); i += 2) {
    const auto& key = *root.items[i];
    if (key.kind == Value::Kind::kString && (key.text == "state_dict" || key.text == "model")) {
      if (const Value* inner = find_state_dict(*root.items[i + 1], depth + 1)) return inner;
    }
  }
  return nullptr;
}

}  // namespace

std::vector<PickledTensor> parse_pickled_state_dict(const std::vector<unsigned char>& pickle,
                                                    const std::string& label) {
  Machine machine(pickle, label);
  const ValuePtr root = machine.run();
  const Value* dict = find_state_dict(*root);
  if (dict == nullptr) throw Error(label + ": the checkpoint is not a state_dict of tensors");
  std::vector<PickledTensor> out;
  for (std::size_t i = 0; i + 1 < dict->items.size(); i += 2) {
    if (dict->items[i]->kind != Value::Kind::kString)
      throw Error(label + ": non-string key in state_dict");
    PickledTensor t = dict->items[i + 1]->tensor;
    t.name = dict->items[i]->text;
    out.push_back(std::move(t));
  }
  return out;
}

}  // namespace featurebooster::detail
