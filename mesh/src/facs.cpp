#include "superpose/mesh/facs.hpp"

#include <algorithm>
#include <cctype>
#include <cstdio>

namespace superpose {

std::string to_string(FaceRegion r) {
  switch (r) {
    case FaceRegion::brows: return "brows";
    case FaceRegion::eyes: return "eyes";
    case FaceRegion::nose: return "nose";
    case FaceRegion::cheeks: return "cheeks";
    case FaceRegion::mouth: return "mouth";
    case FaceRegion::chin: return "chin";
  }
  return "unknown";
}

const std::vector<ActionUnit>& facs_table() {
  using R = FaceRegion;
  static const std::vector<ActionUnit> table = {
      {1, "Inner Brow Raiser", R::brows, true},     {2, "Outer Brow Raiser", R::brows, true},
      {4, "Brow Lowerer", R::brows, true},          {5, "Upper Lid Raiser", R::eyes, true},
      {6, "Cheek Raiser", R::cheeks, true},         {7, "Lid Tightener", R::eyes, true},
      {8, "Lips Toward Each Other", R::mouth, false}, {9, "Nose Wrinkler", R::nose, false},
      {10, "Upper Lip Raiser", R::mouth, true},     {11, "Nasolabial Deepener", R::cheeks, true},
      {12, "Lip Corner Puller", R::mouth, true},    {13, "Sharp Lip Puller", R::cheeks, true},
      {14, "Dimpler", R::mouth, true},              {15, "Lip Corner Depressor", R::mouth, true},
      {16, "Lower Lip Depressor", R::mouth, true},  {17, "Chin Raiser", R::chin, false},
      {18, "Lip Puckerer", R::mouth, false},        {19, "Tongue Show", R::mouth, false},
      {20, "Lip Stretcher", R::mouth, true},        {21, "Neck Tightener", R::chin, false},
      {22, "Lip Funneler", R::mouth, false},        {23, "Lip Tightener", R::mouth, false},
      {24, "Lip Pressor", R::mouth, false},         {25, "Lips Part", R::mouth, false},
      {26, "Jaw Drop", R::chin, false},             {27, "Mouth Stretch", R::mouth, false},
      {28, "Lip Suck", R::mouth, false},            {29, "Jaw Thrust", R::chin, false},
      {30, "Jaw Sideways", R::chin, true},          {31, "Jaw Clencher", R::chin, false},
      {32, "Lip Bite", R::mouth, false},            {33, "Cheek Blow", R::cheeks, true},
      {34, "Cheek Puff", R::cheeks, true},          {35, "Cheek Suck", R::cheeks, true},
      {36, "Tongue Bulge", R::mouth, false},        {37, "Lip Wipe", R::mouth, false},
      {38, "Nostril Dilator", R::nose, false},      {39, "Nostril Compressor", R::nose, false},
      {41, "Lid Droop", R::eyes, true},             {42, "Slit", R::eyes, true},
      {43, "Eyes Closed", R::eyes, true},           {44, "Squint", R::eyes, true},
      {45, "Blink", R::eyes, true},                 {46, "Wink", R::eyes, true},
  };
  return table;
}

const ActionUnit* find_action_unit(int code) {
  for (const auto& au : facs_table())
    if (au.code == code) return &au;
  return nullptr;
}

std::optional<ParsedShapeName> parse_shape_name(const std::string& name) {
  if (name.size() < 3) return std::nullopt;
  if (std::toupper(static_cast<unsigned char>(name[0])) != 'A' || std::toupper(static_cast<unsigned char>(name[1])) != 'U')
    return std::nullopt;
  size_t i = 2;
  int code = 0;
  size_t digits = 0;
  while (i < name.size() && std::isdigit(static_cast<unsigned char>(name[i]))) {
    code = code * 10 + (name[i] - '0');
    ++i;
    if (++digits > 3) return std::nullopt;
  }
  if (digits == 0) return std::nullopt;
  ParsedShapeName out;
  out.code = code;
  if (i == name.size()) return out;
  if (name.size() - i != 2 || name[i] != '_') return std::nullopt;
  const char s = static_cast<char>(std::toupper(static_cast<unsigned char>(name[i + 1])));
  if (s == 'L') out.side = Side::left;
  else if (s == 'R') out.side = Side::right;
  else return std::nullopt;
  return out;
}

std::string canonical_shape_name(const std::string& name) {
  const auto p = parse_shape_name(name);
  if (!p) return {};
  char buf[16];
  std::snprintf(buf, sizeof buf, "AU%02d", p->code);
  std::string out = buf;
  if (p->side == Side::left) out += "_L";
  if (p->side == Side::right) out += "_R";
  return out;
}

std::string facs_label(const std::string& name) {
  const auto p = parse_shape_name(name);
  if (!p) return {};
  const ActionUnit* au = find_action_unit(p->code);
  if (!au) return {};
  std::string label = au->name;
  if (p->side == Side::left) label += " Left";
  if (p->side == Side::right) label += " Right";
  return label;
}

std::optional<FaceRegion> facs_region(const std::string& name) {
  const auto p = parse_shape_name(name);
  if (!p) return std::nullopt;
  const ActionUnit* au = find_action_unit(p->code);
  if (!au) return std::nullopt;
  return au->region;
}

std::string corrective_name(const std::vector<std::string>& members) {
  std::string out;
  for (size_t i = 0; i < members.size(); ++i) {
    if (i) out += '+';
    out += members[i];
  }
  return out;
}

std::vector<std::string> split_combination(const std::string& name) {
  std::vector<std::string> parts;
  size_t start = 0;
  for (;;) {
    const size_t plus = name.find('+', start);
    std::string part = name.substr(start, plus == std::string::npos ? std::string::npos : plus - start);
    const auto b = part.find_first_not_of(" \t");
    const auto e = part.find_last_not_of(" \t");
    parts.push_back(b == std::string::npos ? std::string() : part.substr(b, e - b + 1));
    if (plus == std::string::npos) break;
    start = plus + 1;
  }
  return parts;
}

namespace {
std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}
int edit_distance(const std::string& a, const std::string& b) {
  std::vector<int> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = static_cast<int>(j);
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = static_cast<int>(i);
    for (size_t j = 1; j <= b.size(); ++j)
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
    prev.swap(cur);
  }
  return prev[b.size()];
}
}  // namespace

std::vector<std::string> suggest_shape_names(const std::string& text, int max_results) {
  // Score every table entry (and its sided variants) by the edit distance of the lower-cased muscle
  // name or code to the text, with a bonus for a word the two share (e.g. "smile" has none, "pucker"
  // matches "Lip Puckerer" by substring).
  const std::string t = lower(text);
  std::vector<std::pair<int, std::string>> scored;
  for (const auto& au : facs_table()) {
    char code[16];
    std::snprintf(code, sizeof code, "AU%02d", au.code);
    const std::string n = lower(au.name);
    int score = std::min(edit_distance(t, n), edit_distance(t, lower(code)));
    for (size_t s = 0; s + 3 <= t.size(); ++s)
      if (n.find(t.substr(s, std::min<size_t>(5, t.size() - s))) != std::string::npos) {
        score -= 10;
        break;
      }
    scored.emplace_back(score, std::string(code) + " (" + au.name + ")");
  }
  std::stable_sort(scored.begin(), scored.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<std::string> out;
  for (int i = 0; i < max_results && i < static_cast<int>(scored.size()); ++i) out.push_back(scored[static_cast<size_t>(i)].second);
  return out;
}

}  // namespace superpose
